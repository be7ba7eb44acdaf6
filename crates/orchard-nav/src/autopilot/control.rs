//! The control cycle (first paper, "Vehicle": pure pursuit of a look-ahead point 1.5 m ahead,
//! and "Path Generation and Turning"): the stop conditions first, in order — a latched stop
//! (localization lost, a failed row entry, both posts of a row end missing with the pose along
//! the lane too uncertain), missing or stale inputs, an obstacle in the corridor — then pure
//! pursuit on the EKF pose along the sampled route at the speed profile's speed, capped at the
//! turn speed while the localizer is `Degraded`, and `Done` at the route's end. Row entries
//! and completions are judged here from the EKF pose against each row leg's row-end lines.

use std::time::Instant;

use cpu_time::ThreadTime;
use orchard_core::{Iso2, Stamp, Vec2};

use super::plan::LegKind;
use super::report::{PilotCommand, PilotEvent, RouteProgress};
use super::Autopilot;
use crate::localization::Health;
use crate::pure_pursuit::{PathTracker, PurePursuit};

/// A row entry is attempted from this distance before the row-end line along the route (m).
const ATTEMPT_DISTANCE_M: f64 = 3.0;

impl Autopilot {
    /// One control cycle at `stamp` (50 Hz).
    pub fn control(&mut self, stamp: Stamp) -> PilotCommand {
        let t0 = Instant::now();
        let c0 = ThreadTime::try_now().ok();
        let cmd = self.control_inner(stamp);
        match &cmd {
            PilotCommand::Stop { reason } => {
                if self.stopped_reason.as_deref() != Some(reason.as_str()) {
                    self.events.push(PilotEvent::Stopped {
                        stamp,
                        reason: reason.clone(),
                    });
                    self.stopped_reason = Some(reason.clone());
                }
            }
            PilotCommand::Drive { .. } => {
                if self.stopped_reason.take().is_some() {
                    self.events.push(PilotEvent::Resumed { stamp });
                }
            }
            PilotCommand::Done => {}
        }
        self.timing.control.add(t0.elapsed());
        if let Some(d) = c0.and_then(|c| c.try_elapsed().ok()) {
            self.timing.control_cpu.add(d);
        }
        cmd
    }

    fn hold(&self, steer: f64) -> PilotCommand {
        PilotCommand::Drive {
            speed_m_s: 0.0,
            steer_rad: steer,
        }
    }

    fn control_inner(&mut self, stamp: Stamp) -> PilotCommand {
        if self.done {
            return PilotCommand::Done;
        }
        if let Some(reason) = &self.latched {
            return PilotCommand::Stop {
                reason: reason.clone(),
            };
        }
        let t = stamp.0;
        let first = *self.inputs.first_control_ns.get_or_insert(t);
        let s = self.cfg.safety.clone();
        let in_grace = t.saturating_sub(first) as f64 * 1e-9 <= s.startup_grace_s;
        let bad = || match &self.inputs.last_bad {
            Some(b) => format!(" ({} bad messages, last: {b})", self.inputs.bad_messages),
            None => String::new(),
        };
        let missing = if self.inputs.mount.is_none() {
            Some("no base_link → lidar_mount transform on /tf_static".to_string())
        } else {
            match self.inputs.last_encoder_ns {
                None => Some("no valid encoder reading on /vehicle/joint_states".to_string()),
                Some(e) if t > e && (t - e) as f64 * 1e-9 > s.encoder_timeout_s => Some(format!(
                    "no valid encoder reading for {:.2} s (limit {:.2} s)",
                    (t - e) as f64 * 1e-9,
                    s.encoder_timeout_s
                )),
                _ => match self.inputs.last_scan_ns {
                    None => Some(
                        "no usable scan line on /lidar/scan (with /lidar/motor readings around it)"
                            .to_string(),
                    ),
                    Some(l) if t > l && (t - l) as f64 * 1e-9 > s.scan_timeout_s => Some(format!(
                        "no usable scan line for {:.2} s (limit {:.2} s)",
                        (t - l) as f64 * 1e-9,
                        s.scan_timeout_s
                    )),
                    _ => None,
                },
            }
        };
        if let Some(why) = missing {
            if in_grace {
                return self.hold(0.0);
            }
            return PilotCommand::Stop {
                reason: format!("inputs: {why}{}", bad()),
            };
        }
        let est = self.loc.estimate();
        let pose = Iso2::new(est.position(), est.theta);
        self.judge_rows(
            Stamp(self.inputs.last_encoder_ns.unwrap_or(t)),
            est.position(),
        );
        if let Some(reason) = &self.latched {
            return PilotCommand::Stop {
                reason: reason.clone(),
            };
        }
        if let Some((_, b)) = self.blocked {
            let cleared = self
                .clear_since_ns
                .is_some_and(|c| t.saturating_sub(c) as f64 * 1e-9 >= s.obstacle_clear_s);
            if !cleared {
                return PilotCommand::Stop {
                    reason: format!(
                        "obstacle in the driving corridor {:.1} m ahead of the front bumper: {} lidar returns over the last {} scan lines, nearest {:.2} m from the route, not explained by a mapped tree row or post (corridor {:.1} m long, {:.2} m wide)",
                        b.distance_m,
                        b.points,
                        b.lines,
                        b.off_route_m,
                        s.obstacle_distance_m,
                        self.cfg.vehicle.width_m + 2.0 * s.corridor_margin_m
                    ),
                };
            }
            self.blocked = None;
            self.clear_since_ns = None;
        }
        let pp = PurePursuit {
            lookahead_m: self.cfg.lookahead_m,
            vehicle: self.cfg.vehicle,
        };
        let from = self.track_index;
        let mut tracker = PathTracker::new(&self.plan.samples[from..]);
        let cmd = tracker.command(&pp, &pose);
        let s_now = tracker.progress_m();
        self.track_index = self.plan.index_at(s_now).max(from);
        let last = self.plan.samples[self.plan.samples.len() - 1];
        let remaining = self.plan.length() - s_now;
        let past_end =
            last.tangent().dot(&(est.position() - last.position)) >= -self.cfg.arrive_tolerance_m;
        if remaining <= self.cfg.arrive_tolerance_m
            || (remaining < 2.0 * self.cfg.lookahead_m && past_end)
        {
            self.done = true;
            self.events.push(PilotEvent::Finished { stamp });
            return PilotCommand::Done;
        }
        let mut v = self.plan.speed_at(s_now).max(self.cfg.min_speed_mps);
        if matches!(self.loc.health(), Health::Degraded { .. }) {
            v = v.min(self.cfg.turn_speed_mps);
        }
        PilotCommand::Drive {
            speed_m_s: v,
            steer_rad: cmd.steer_rad,
        }
    }

    /// Row entry and completion events from the EKF position `p`.
    fn judge_rows(&mut self, stamp: Stamp, p: Vec2) {
        let s_now = self.plan.samples.get(self.track_index).map_or(0.0, |q| q.s);
        for k in 0..self.plan.legs.len() {
            let leg = self.plan.legs[k];
            let LegKind::Row { lane, .. } = leg.kind else {
                continue;
            };
            if s_now < leg.s_start - ATTEMPT_DISTANCE_M - 2.0 || s_now > leg.s_end + 2.0 {
                continue;
            }
            let u = (leg.end - leg.start)
                .try_normalize(1e-9)
                .unwrap_or(Vec2::x());
            let n = Vec2::new(-u.y, u.x);
            let st = &mut self.rows[k];
            if !st.attempted && s_now >= leg.s_start - ATTEMPT_DISTANCE_M {
                st.attempted = true;
                self.events
                    .push(PilotEvent::RowEntryAttempted { stamp, lane });
            }
            if st.attempted && !st.entered && !st.failed && u.dot(&(p - leg.start)) >= 0.0 {
                let offset = n.dot(&(p - leg.start));
                if offset.abs() <= self.cfg.safety.max_entry_offset_m {
                    st.entered = true;
                    self.events.push(PilotEvent::RowEntered {
                        stamp,
                        lane,
                        offset_m: offset,
                    });
                } else {
                    st.failed = true;
                    self.events.push(PilotEvent::RowEntryFailed {
                        stamp,
                        lane,
                        offset_m: offset,
                    });
                    let reason = format!(
                        "entry into lane {lane} failed: the rear axle crossed the row-end line {:.2} m from the lane's driving line (limit {:.2} m)",
                        offset.abs(),
                        self.cfg.safety.max_entry_offset_m
                    );
                    self.latch(reason);
                }
            }
            let st = &mut self.rows[k];
            if st.entered && !st.completed && u.dot(&(p - leg.end)) >= 0.0 {
                st.completed = true;
                self.events.push(PilotEvent::RowCompleted { stamp, lane });
            }
        }
    }

    /// Where the vehicle is on its route.
    pub fn progress(&self) -> RouteProgress {
        let s = self.plan.samples.get(self.track_index).map_or(0.0, |q| q.s);
        let leg = self.plan.leg_at(s);
        let lanes_total = self
            .plan
            .legs
            .iter()
            .filter(|l| matches!(l.kind, LegKind::Row { .. }))
            .count();
        RouteProgress {
            s_m: s,
            length_m: self.plan.length(),
            leg,
            legs: self.plan.legs.len(),
            leg_kind: self.plan.legs[leg].kind,
            lanes_entered: self.rows.iter().filter(|r| r.entered).count(),
            lanes_completed: self.rows.iter().filter(|r| r.completed).count(),
            lanes_total,
            done: self.done,
        }
    }
}

//! PNG plots of an evaluation, in the spirit of evo's `--plot`: the trajectories in the plane
//! of their two widest axes (x-y for a ground robot) with the estimate coloured by error, and
//! the error over time (or index) with its mean, median and RMSE.
//!
//! Text needs system fonts; when none can be loaded the plots are drawn without labels rather
//! than failing.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::error::{EvalError, Result};
use crate::pipeline::Evaluation;
use crate::relation::PoseRelation;

const SIZE: (u32, u32) = (1000, 750);

/// Maps `v ∈ [0, 1]` to a blue–green–yellow–red colour ramp.
pub fn ramp(v: f64) -> RGBColor {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let stops = [
        (0.0, (49, 54, 149)),
        (0.33, (26, 152, 80)),
        (0.66, (254, 224, 50)),
        (1.0, (215, 48, 39)),
    ];
    for w in stops.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if v <= b {
            let f = (v - a) / (b - a);
            let mix = |x: u8, y: u8| (x as f64 + f * (y as f64 - x as f64)).round() as u8;
            return RGBColor(mix(ca.0, cb.0), mix(ca.1, cb.1), mix(ca.2, cb.2));
        }
    }
    RGBColor(215, 48, 39)
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

fn plot_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> EvalError + '_ {
    move |e| EvalError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The two axes with the largest extent of the reference (x-y for ground robots, x-z for
/// KITTI's camera frame).
fn plane(ev: &Evaluation) -> (usize, usize) {
    let mut spread = [0.0f64; 3];
    for (k, s) in spread.iter_mut().enumerate() {
        let (lo, hi) = bounds(ev.reference.poses.iter().map(|p| p.t[k]));
        *s = hi - lo;
    }
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&i, &j| spread[j].total_cmp(&spread[i]));
    let (a, b) = (axes[0].min(axes[1]), axes[0].max(axes[1]));
    (a, b)
}

/// x-axis values of the errors: seconds from the estimate's first stamp, or indices.
fn x_values(ev: &Evaluation) -> (Vec<f64>, &'static str) {
    match &ev.estimate.stamps {
        Some(s) if !s.is_empty() => (
            ev.pairs.iter().map(|&(_, j)| s[j] - s[0]).collect(),
            "t (s)",
        ),
        _ => (ev.pairs.iter().map(|&(_, j)| j as f64).collect(), "index"),
    }
}

fn draw_trajectory(path: &Path, ev: &Evaluation, title: &str, text: bool) -> Result<()> {
    let e = plot_err(path);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (a, b_axis) = plane(ev);
    let project = |p: &crate::pose::Pose| (p.t[a], p.t[b_axis]);
    let ref_xy: Vec<(f64, f64)> = ev.reference.poses.iter().map(project).collect();
    let est_xy: Vec<(f64, f64)> = ev.estimate.poses.iter().map(project).collect();
    let names = ["x (m)", "y (m)", "z (m)"];
    let (x0, x1) = bounds(ref_xy.iter().chain(&est_xy).map(|p| p.0));
    let (y0, y1) = bounds(ref_xy.iter().chain(&est_xy).map(|p| p.1));
    // Equal scale on both axes.
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let aspect = SIZE.0 as f64 / SIZE.1 as f64;
    let half_h = ((x1 - x0) / aspect).max(y1 - y0) / 2.0;
    let half_w = half_h * aspect;
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = b
        .build_cartesian_2d(cx - half_w..cx + half_w, cy - half_h..cy + half_h)
        .map_err(&e)?;
    if text {
        chart
            .configure_mesh()
            .x_desc(names[a])
            .y_desc(names[b_axis])
            .draw()
            .map_err(&e)?;
    }
    chart
        .draw_series(LineSeries::new(
            ref_xy.iter().copied(),
            RGBColor(120, 120, 120).stroke_width(2),
        ))
        .map_err(&e)?;
    let (lo, hi) = (ev.stats.min, ev.stats.max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut colour_at = vec![None; est_xy.len()];
    for (k, &(_, j)) in ev.pairs.iter().enumerate() {
        colour_at[j] = Some(ramp((ev.errors[k] - lo) / span));
    }
    // Segments between pair ends take the colour of the pair that ends after them.
    let mut carry = None;
    for c in colour_at.iter_mut().rev() {
        match c {
            Some(_) => carry = *c,
            None => *c = carry,
        }
    }
    chart
        .draw_series(
            est_xy
                .windows(2)
                .zip(colour_at.iter().skip(1))
                .map(|(w, c)| {
                    let col = c.unwrap_or(RGBColor(160, 160, 160));
                    PathElement::new(vec![w[0], w[1]], col.stroke_width(3))
                }),
        )
        .map_err(&e)?;
    if text {
        root.draw(&Text::new(
            format!("error {lo:.4} .. {hi:.4}"),
            (20, SIZE.1 as i32 - 25),
            ("sans-serif", 16),
        ))
        .map_err(&e)?;
    }
    for i in 0..100 {
        let c = ramp(i as f64 / 99.0);
        let x = SIZE.0 as i32 - 240 + 2 * i;
        root.draw(&Rectangle::new(
            [(x, SIZE.1 as i32 - 30), (x + 2, SIZE.1 as i32 - 15)],
            c.filled(),
        ))
        .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

fn draw_errors(path: &Path, ev: &Evaluation, title: &str, text: bool) -> Result<()> {
    let e = plot_err(path);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (xs, xlabel) = x_values(ev);
    let (x0, x1) = bounds(xs.iter().copied());
    let (_, y1) = bounds(ev.errors.iter().copied());
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(70);
    }
    let mut chart = b
        .build_cartesian_2d(x0..x1, 0.0..y1.max(1e-12))
        .map_err(&e)?;
    if text {
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc("error")
            .draw()
            .map_err(&e)?;
    }
    chart
        .draw_series(LineSeries::new(
            xs.iter().copied().zip(ev.errors.iter().copied()),
            RGBColor(31, 119, 180),
        ))
        .map_err(&e)?;
    for (name, v, col) in [
        ("rmse", ev.stats.rmse, RGBColor(214, 39, 40)),
        ("mean", ev.stats.mean, RGBColor(44, 160, 44)),
        ("median", ev.stats.median, RGBColor(255, 127, 14)),
    ] {
        let s = chart
            .draw_series(LineSeries::new([(x0, v), (x1, v)], col.stroke_width(2)))
            .map_err(&e)?;
        if text {
            s.label(format!("{name} {v:.4}")).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Writes `<kind>_trajectory.png` and `<kind>_error.png` into `dir`; returns their paths.
pub fn write_plots(
    dir: &Path,
    kind: &str,
    ev: &Evaluation,
    relation: PoseRelation,
) -> Result<Vec<PathBuf>> {
    let unit = relation.unit();
    let title = if unit.is_empty() {
        format!("{} {}", kind.to_uppercase(), relation)
    } else {
        format!("{} {} ({unit})", kind.to_uppercase(), relation)
    };
    let traj = dir.join(format!("{kind}_trajectory.png"));
    let err = dir.join(format!("{kind}_error.png"));
    if draw_trajectory(&traj, ev, &title, true).is_err() {
        draw_trajectory(&traj, ev, &title, false)?;
    }
    if draw_errors(&err, ev, &title, true).is_err() {
        draw_errors(&err, ev, &title, false)?;
    }
    Ok(vec![traj, err])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{ape, rpe, CommonOptions, RpeOptions};
    use crate::pose::{Pose, Trajectory};

    fn circle(n: usize, r: f64) -> Trajectory {
        Trajectory {
            stamps: Some((0..n).map(|i| i as f64 * 0.1).collect()),
            poses: (0..n)
                .map(|i| {
                    let a = i as f64 * 0.05;
                    Pose::from_quat_wxyz(
                        [r * a.cos(), r * a.sin(), 0.01 * i as f64],
                        [1.0, 0.0, 0.0, 0.0],
                    )
                })
                .collect(),
        }
    }

    #[test]
    fn writes_pngs() {
        let dir = tempfile::tempdir().unwrap();
        let ev = ape(
            circle(100, 5.0),
            circle(100, 5.2),
            &CommonOptions::default(),
        )
        .unwrap();
        let files = write_plots(dir.path(), "ape", &ev, PoseRelation::TransPart).unwrap();
        let rp = rpe(
            circle(100, 5.0),
            circle(100, 5.2),
            &CommonOptions::default(),
            &RpeOptions::default(),
        )
        .unwrap();
        let more = write_plots(dir.path(), "rpe", &rp, PoseRelation::TransPart).unwrap();
        for f in files.iter().chain(&more) {
            let bytes = std::fs::read(f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG", "{}", f.display());
        }
    }

    #[test]
    fn ramp_ends() {
        assert_eq!(ramp(0.0), RGBColor(49, 54, 149));
        assert_eq!(ramp(1.0), RGBColor(215, 48, 39));
        assert_eq!(ramp(f64::NAN), RGBColor(49, 54, 149));
    }
}

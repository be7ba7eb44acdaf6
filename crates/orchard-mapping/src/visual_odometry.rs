//! The second paper's visual odometry run on a bag's RGB-D streams (§2.2: ORB-SLAM3 as
//! RTAB-Map's external odometry): grey images and aligned depth paired by time stamp as
//! `rgbd_sync` and `message_filters::ApproximateTime` do (queue 10, slop 0.05 s, the paper's
//! settings), the calibration from `CameraInfo`, the camera's mount from `/tf_static`, and the
//! tracker of [`orchard_vision::odometry`]. The output is the trajectory of the base frame, in
//! an odometry frame where it starts at the origin.

use std::collections::VecDeque;

use nalgebra::Isometry3;
use orchard_core::Stamp;
use orchard_io::ros::{CameraInfo, Image};
use orchard_io::{BagReader, IoError};
use orchard_vision::camera::Pinhole;
use orchard_vision::image::GrayImage;
use orchard_vision::odometry::{RgbdImage, TrackState, VisualOdometry, VoParams};

use crate::streams::{static_transform, StreamError};

/// Topic names of the camera streams.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTopics {
    /// Grey or colour image (`mono8`, `rgb8`, `bgr8`, `rgba8`, `bgra8`).
    pub image: String,
    /// Depth aligned to the image (`16UC1` mm or `32FC1` m).
    pub depth: String,
    /// The image's calibration.
    pub info: String,
    /// Static transforms.
    pub tf_static: String,
    /// The vehicle's base frame.
    pub base_frame: String,
}

impl Default for CameraTopics {
    fn default() -> Self {
        CameraTopics {
            image: "/camera/color/image_raw".into(),
            depth: "/camera/aligned_depth_to_color/image_raw".into(),
            info: "/camera/color/camera_info".into(),
            tf_static: "/tf_static".into(),
            base_frame: orchard_core::frames::BASE_LINK.into(),
        }
    }
}

/// Largest stamp difference of a paired image and depth (s): the paper's slop.
pub const SYNC_SLOP_S: f64 = 0.05;
/// Messages held per stream while looking for a partner: the paper's queue size.
pub const SYNC_QUEUE: usize = 10;

/// Why visual odometry could not run.
#[derive(Debug, thiserror::Error)]
pub enum VisualError {
    /// The bag could not be read.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The camera mount could not be found.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The calibration topic has no message.
    #[error("{path}: {topic} has no CameraInfo message: the camera's intrinsics are unknown")]
    NoCameraInfo {
        /// Bag path.
        path: String,
        /// Topic.
        topic: String,
    },
    /// An image is not what its header says or what is supported.
    #[error("{path}: message {index} on {topic}: {reason}")]
    Image {
        /// Bag path.
        path: String,
        /// Topic.
        topic: String,
        /// Message index on the topic.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// No image could be paired with a depth image.
    #[error("{path}: no image on {image} has a depth image on {depth} within {slop} s")]
    NoFrames {
        /// Bag path.
        path: String,
        /// Image topic.
        image: String,
        /// Depth topic.
        depth: String,
        /// The slop (s).
        slop: f64,
    },
}

/// One frame's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisualSample {
    /// Image stamp.
    pub stamp: Stamp,
    /// Base frame in the odometry frame.
    pub pose: Isometry3<f64>,
    /// How the frame was tracked.
    pub state: TrackState,
    /// Inliers of its pose.
    pub inliers: usize,
    /// CPU time of the frame (s).
    pub cpu_s: f64,
    /// The keyframe it was placed from.
    pub reference: usize,
    /// Its camera in that keyframe's camera frame.
    pub t_ref_frame: Isometry3<f64>,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct VisualRun {
    /// Per frame.
    pub samples: Vec<VisualSample>,
    /// Keyframes made.
    pub keyframes: usize,
    /// Map points made.
    pub map_points: usize,
    /// Images left without a depth partner.
    pub unpaired_images: usize,
    /// The tracker after the last frame: its keyframes, for loop closure.
    pub odometry: VisualOdometry,
    /// base frame → camera optical frame.
    pub base_to_camera: Isometry3<f64>,
}

/// Header stamp in ns (signed: a stamp before 1970 is still ordered).
fn stamp_ns(img: &Image) -> i128 {
    img.header.stamp.sec as i128 * 1_000_000_000 + img.header.stamp.nanosec as i128
}

/// Grey pixels of a `mono8` / `rgb8` / `bgr8` / `rgba8` / `bgra8` image.
pub fn gray_of(img: &Image) -> Result<GrayImage, String> {
    let (w, h) = (img.width as usize, img.height as usize);
    let channels = match img.encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        other => {
            return Err(format!(
            "image encoding {other:?} is not supported: expected mono8, rgb8, bgr8, rgba8 or bgra8"
        ))
        }
    };
    let step = img.step as usize;
    if w == 0 || h == 0 || step < w * channels || img.data.len() < step * (h - 1) + w * channels {
        return Err(format!(
            "{w} x {h} {} image with step {step} needs {} bytes, has {}",
            img.encoding,
            step * h.saturating_sub(1) + w * channels,
            img.data.len()
        ));
    }
    let bgr = img.encoding.starts_with("bgr");
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &img.data[y * step..y * step + w * channels];
        match channels {
            1 => data.extend_from_slice(row),
            _ => data.extend(row.chunks_exact(channels).map(|p| {
                let (r, b) = if bgr { (p[2], p[0]) } else { (p[0], p[2]) };
                (0.299 * r as f64 + 0.587 * p[1] as f64 + 0.114 * b as f64).round() as u8
            })),
        }
    }
    GrayImage::new(w, h, data).ok_or_else(|| "image size mismatch".to_string())
}

/// Depth in metres of a `16UC1` (mm) or `32FC1` (m) image; 0 and NaN mean no depth.
pub fn depth_of(img: &Image) -> Result<Vec<f32>, String> {
    let (w, h) = (img.width as usize, img.height as usize);
    /// Converts one pixel's bytes (big-endian or not) to metres.
    type ToMetres = fn(&[u8], bool) -> f32;
    let (bytes, to_m): (usize, ToMetres) = match img.encoding.as_str() {
        "16UC1" | "mono16" => (2, |b, be| {
            let v = if be {
                u16::from_be_bytes([b[0], b[1]])
            } else {
                u16::from_le_bytes([b[0], b[1]])
            };
            v as f32 / 1000.0
        }),
        "32FC1" => (4, |b, be| {
            let a = [b[0], b[1], b[2], b[3]];
            if be {
                f32::from_be_bytes(a)
            } else {
                f32::from_le_bytes(a)
            }
        }),
        other => {
            return Err(format!(
                "depth encoding {other:?} is not supported: expected 16UC1 (mm) or 32FC1 (m)"
            ))
        }
    };
    let step = img.step as usize;
    if w == 0 || h == 0 || step < w * bytes || img.data.len() < step * (h - 1) + w * bytes {
        return Err(format!(
            "{w} x {h} {} depth with step {step} needs {} bytes, has {}",
            img.encoding,
            step * h.saturating_sub(1) + w * bytes,
            img.data.len()
        ));
    }
    let be = img.is_bigendian != 0;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &img.data[y * step..y * step + w * bytes];
        out.extend(row.chunks_exact(bytes).map(|b| to_m(b, be)));
    }
    Ok(out)
}

/// Runs visual odometry over the camera streams of `bag`; `progress(fraction)` now and then.
pub fn visual_odometry(
    bag: &BagReader,
    topics: &CameraTopics,
    params: &VoParams,
    progress: &mut dyn FnMut(f64),
) -> Result<VisualRun, VisualError> {
    let path = bag.path().display().to_string();
    let infos = bag.messages::<CameraInfo>(&topics.info)?;
    let Some((_, info)) = infos.first() else {
        return Err(VisualError::NoCameraInfo {
            path,
            topic: topics.info.clone(),
        });
    };
    let k = info.k;
    if !(k[0] > 0.0 && k[4] > 0.0 && k.iter().all(|v| v.is_finite())) {
        return Err(VisualError::Image {
            path,
            topic: topics.info.clone(),
            index: 0,
            reason: format!("camera matrix K = {k:?} has no positive focal lengths"),
        });
    }
    let cam = Pinhole {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        width: info.width as usize,
        height: info.height as usize,
    };
    let base_to_cam = static_transform(
        bag,
        &topics.tf_static,
        &topics.base_frame,
        &info.header.frame_id,
    )?;
    let total = bag
        .topics()
        .iter()
        .find(|t| t.topic == topics.image)
        .map_or(1, |t| t.count.max(1));
    let mut vo = VisualOdometry::new(cam, params.clone(), base_to_cam);
    let cam_to_base = base_to_cam.inverse();
    let mut images: VecDeque<(usize, Image)> = VecDeque::new();
    let mut depths: VecDeque<(usize, Image)> = VecDeque::new();
    let mut counts = [0usize; 2];
    let mut samples = Vec::new();
    let mut unpaired = 0;
    let slop_ns = (SYNC_SLOP_S * 1e9) as i128;
    let mut process = |img: Image,
                       img_index: usize,
                       dep: Image,
                       dep_index: usize,
                       samples: &mut Vec<VisualSample>|
     -> Result<(), VisualError> {
        let err = |topic: &str, index: usize, reason: String| VisualError::Image {
            path: bag.path().display().to_string(),
            topic: topic.into(),
            index,
            reason,
        };
        let gray = gray_of(&img).map_err(|r| err(&topics.image, img_index, r))?;
        let depth_m = depth_of(&dep).map_err(|r| err(&topics.depth, dep_index, r))?;
        if (gray.width, gray.height) != (cam.width, cam.height) || depth_m.len() != gray.data.len()
        {
            return Err(err(
                &topics.image,
                img_index,
                format!(
                    "image {} x {} and depth {} x {} do not match the calibration's {} x {}",
                    gray.width, gray.height, dep.width, dep.height, cam.width, cam.height
                ),
            ));
        }
        let clock = cpu_time::ThreadTime::try_now().ok();
        let r = vo.track(&RgbdImage { gray, depth_m });
        let cpu_s = clock.map_or(0.0, |c| c.elapsed().as_secs_f64());
        let stamp =
            Stamp::from_ros(img.header.stamp.sec, img.header.stamp.nanosec).ok_or_else(|| {
                err(
                    &topics.image,
                    img_index,
                    format!(
                        "header stamp {}.{:09} s is before 1970",
                        img.header.stamp.sec, img.header.stamp.nanosec
                    ),
                )
            })?;
        samples.push(VisualSample {
            stamp,
            pose: r.t_wc * cam_to_base,
            state: r.state,
            inliers: r.inliers,
            cpu_s,
            reference: r.reference,
            t_ref_frame: r.t_ref_frame,
        });
        Ok(())
    };
    bag.for_each::<Image, VisualError>(&[&topics.image, &topics.depth], |which, _, msg| {
        let index = counts[which];
        counts[which] += 1;
        if which == 0 {
            images.push_back((index, msg));
        } else {
            depths.push_back((index, msg));
        }
        // Pair the oldest image with its nearest depth once no later depth can be nearer.
        while let Some((_, img)) = images.front() {
            let t = stamp_ns(img);
            let Some(newest) = depths.back() else { break };
            if (stamp_ns(&newest.1)) < t && depths.len() < SYNC_QUEUE {
                break; // a nearer depth may still come
            }
            let best = depths
                .iter()
                .enumerate()
                .min_by_key(|(_, (_, d))| (stamp_ns(d) - t).abs())
                .map(|(j, (_, d))| (j, (stamp_ns(d) - t).abs()));
            let (img_index, img) = images.pop_front().expect("front exists");
            match best {
                Some((j, dt)) if dt <= slop_ns => {
                    let (dep_index, dep) = depths.remove(j).expect("index in range");
                    // Depths older than the pair's can no longer pair with anything newer.
                    let cut = stamp_ns(&dep);
                    depths.retain(|(_, d)| stamp_ns(d) > cut);
                    process(img, img_index, dep, dep_index, &mut samples)?;
                    if samples.len() % 20 == 0 {
                        progress(samples.len() as f64 / total as f64);
                    }
                }
                _ => unpaired += 1,
            }
        }
        while images.len() > SYNC_QUEUE {
            images.pop_front();
            unpaired += 1;
        }
        while depths.len() > SYNC_QUEUE {
            depths.pop_front();
        }
        Ok(())
    })?;
    progress(1.0);
    if samples.is_empty() {
        return Err(VisualError::NoFrames {
            path,
            image: topics.image.clone(),
            depth: topics.depth.clone(),
            slop: SYNC_SLOP_S,
        });
    }
    Ok(VisualRun {
        samples,
        keyframes: vo.keyframe_count(),
        map_points: vo.point_count(),
        unpaired_images: unpaired + images.len(),
        odometry: vo,
        base_to_camera: base_to_cam,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use orchard_io::ros::Header;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            header: Header::default(),
            height,
            width,
            encoding: encoding.into(),
            is_bigendian: 0,
            step,
            data,
        }
    }

    #[test]
    fn colour_images_become_grey_with_the_luma_weights() {
        let rgb = image("rgb8", 2, 1, 6, vec![255, 0, 0, 0, 0, 255]);
        let g = gray_of(&rgb).unwrap();
        assert_eq!(g.data, vec![76, 29]);
        let bgr = image("bgr8", 2, 1, 6, vec![255, 0, 0, 0, 0, 255]);
        assert_eq!(gray_of(&bgr).unwrap().data, vec![29, 76]);
        // Row padding (step > width) is skipped.
        let mono = image("mono8", 2, 2, 4, vec![1, 2, 99, 99, 3, 4, 99, 99]);
        assert_eq!(gray_of(&mono).unwrap().data, vec![1, 2, 3, 4]);
    }

    #[test]
    fn depth_in_millimetres_or_metres_reads_as_metres() {
        let mm = image(
            "16UC1",
            2,
            1,
            4,
            [1500u16, 0].iter().flat_map(|d| d.to_le_bytes()).collect(),
        );
        assert_eq!(depth_of(&mm).unwrap(), vec![1.5, 0.0]);
        let m = image("32FC1", 1, 1, 4, 2.25f32.to_le_bytes().to_vec());
        assert_eq!(depth_of(&m).unwrap(), vec![2.25]);
        let mut be = image("16UC1", 1, 1, 2, 1500u16.to_be_bytes().to_vec());
        be.is_bigendian = 1;
        assert_eq!(depth_of(&be).unwrap(), vec![1.5]);
    }

    #[test]
    fn bad_images_are_refused_with_what_is_wrong() {
        let e = gray_of(&image("yuv422", 2, 2, 4, vec![0; 8])).unwrap_err();
        assert!(e.contains("yuv422") && e.contains("mono8"), "{e}");
        let e = gray_of(&image("mono8", 4, 4, 4, vec![0; 10])).unwrap_err();
        assert!(e.contains("needs 16 bytes, has 10"), "{e}");
        let e = depth_of(&image("16UC1", 4, 1, 4, vec![0; 8])).unwrap_err();
        assert!(e.contains("step 4"), "{e}");
        let e = depth_of(&image("8UC3", 1, 1, 3, vec![0; 3])).unwrap_err();
        assert!(e.contains("16UC1"), "{e}");
    }
}

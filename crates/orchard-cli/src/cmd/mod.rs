//! One module per subcommand.

pub mod demo;
pub mod eval;
pub mod eval_map;
pub mod export;
pub mod graph;
pub mod grid;
pub mod info;
pub mod map;
pub mod map_plots;
pub mod plan;
pub mod run;
pub mod sim;
pub mod vo;
pub mod world;

/// The lidar's topic and frame names in a bag, as flags shared by the commands that read it.
#[derive(clap::Args)]
pub struct LidarTopicArgs {
    /// Scan topic (sensor_msgs/LaserScan).
    #[arg(long, default_value = "/lidar/scan")]
    pub scan_topic: String,
    /// Lidar motor topic (sensor_msgs/JointState).
    #[arg(long, default_value = "/lidar/motor")]
    pub motor_topic: String,
    /// Lidar motor joint name.
    #[arg(long, default_value = "lidar_motor_joint")]
    pub motor_joint: String,
    /// Static transform topic holding the base frame → lidar mount chain.
    #[arg(long, default_value = "/tf_static")]
    pub tf_static_topic: String,
    /// The vehicle's base frame (the mount is the motor messages' frame, chained from it).
    #[arg(long, default_value = "base_link")]
    pub base_frame: String,
}

impl LidarTopicArgs {
    /// The mapper's topic names with these lidar names; the encoder names keep their defaults.
    pub fn topics(&self) -> orchard_mapping::streams::TopicNames {
        orchard_mapping::streams::TopicNames {
            scan: self.scan_topic.clone(),
            motor: self.motor_topic.clone(),
            motor_joint: self.motor_joint.clone(),
            tf_static: self.tf_static_topic.clone(),
            base_frame: self.base_frame.clone(),
            ..Default::default()
        }
    }
}

/// Fails before any work when the folder that `out` is to be written into does not exist, so a
/// long simulation or mapping run does not end in an error it could have given at the start.
pub fn check_output_folder(out: &std::path::Path, flag: &str) -> anyhow::Result<()> {
    let folder = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => return Ok(()),
    };
    if !folder.is_dir() {
        anyhow::bail!(
            "{flag} {}: the folder {} does not exist",
            out.display(),
            folder.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::check_output_folder;
    use std::path::Path;

    #[test]
    fn an_output_in_a_missing_folder_is_refused_before_any_work() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_output_folder(&dir.path().join("run.mcap"), "--out").is_ok());
        assert!(check_output_folder(Path::new("run.mcap"), "--out").is_ok());
        let missing = dir.path().join("no-such-folder").join("run.mcap");
        let e = check_output_folder(&missing, "--out")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--out") && e.contains("no-such-folder") && e.contains("does not exist"),
            "{e}"
        );
    }
}

//! Screening one scan line's trunk sightings against the lane's two tree rows before the trunk
//! odometry and the trunk update use them.
//!
//! On a bumpy grade some scan lines' trunk band passes through the low canopy or the ground:
//! the clusters it finds have a trunk's width but lie off the row, and those that happen to lie
//! on it are off along the row too (on `steep` seed 6, a quarter of the lines in the lanes had
//! 40 % or more of their sightings beside the lane over 0.15 m off the true row line, and their
//! sightings' along error was three times that of the clean lines, 0.27 m against 0.06 m mean).
//! A tree stands within about 0.15 m of its row's line (planting jitter of σ 5 cm), so a
//! sighting beside the lane farther than [`ROW_LINE_GATE_M`] from the nearer row line (placed
//! with the current pose, and beyond three σ of that placement, so that a heading a degree or
//! two off after a turn does not throw out the trunks ahead) is dropped, and a line with more than [`MAX_OFF_ROW_FRACTION`] of
//! its sightings so dropped is dropped whole. Outside the lanes, and for sightings farther to
//! the side than the lane's own rows, nothing is checked.

/// Largest distance of a trunk sighting from its row line (m): planting jitter (σ 5 cm, at
/// most about 0.15 m) plus the pose's lateral error.
pub const ROW_LINE_GATE_M: f64 = 0.2;
/// A line with more than this share of its checked sightings off the row lines is dropped.
pub const MAX_OFF_ROW_FRACTION: f64 = 0.3;
/// Fewest checked sightings for a line to be judged as a whole.
pub const MIN_CHECKED: usize = 3;

/// Which sightings to keep, from each one's distance to its row line (`None`: not checked):
/// `None` when the whole line is dropped.
pub fn screen(offsets: &[Option<f64>]) -> Option<Vec<bool>> {
    let checked = offsets.iter().flatten().count();
    let off = offsets
        .iter()
        .flatten()
        .filter(|&&d| d > ROW_LINE_GATE_M)
        .count();
    if checked >= MIN_CHECKED && off as f64 > MAX_OFF_ROW_FRACTION * checked as f64 {
        return None;
    }
    Some(
        offsets
            .iter()
            .map(|d| d.is_none_or(|d| d <= ROW_LINE_GATE_M))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_row_sightings_are_dropped_and_a_line_mostly_off_the_rows_whole() {
        let keep = screen(&[Some(0.05), Some(0.31), None, Some(0.1), Some(0.02)]).unwrap();
        assert_eq!(keep, vec![true, false, true, true, true]);
        assert_eq!(
            screen(&[Some(0.05), Some(0.31), Some(0.4), Some(0.1)]),
            None
        );
        // Too few checked to judge the line: only the sighting itself goes.
        assert_eq!(
            screen(&[Some(0.5), Some(0.5), None]).unwrap(),
            vec![false, false, true]
        );
        assert_eq!(screen(&[]).unwrap(), Vec::<bool>::new());
    }
}

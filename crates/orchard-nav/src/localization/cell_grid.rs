//! A 2 m grid of point indices for the trunk lookups (`trunk_fix`, `trunk_learning`): every
//! point within one cell size of a query is in the query's cell or one of its eight neighbours.

use std::collections::HashMap;

use nalgebra::Vector2;

/// Cell size (m).
pub(super) const CELL_M: f64 = 2.0;

/// Point indices by grid cell.
#[derive(Debug, Clone, Default)]
pub(super) struct CellGrid {
    cells: HashMap<(i64, i64), Vec<usize>>,
}

fn cell(p: &Vector2<f64>) -> (i64, i64) {
    ((p.x / CELL_M).floor() as i64, (p.y / CELL_M).floor() as i64)
}

impl CellGrid {
    /// Files index `i` under the cell of `p`.
    pub(super) fn insert(&mut self, p: &Vector2<f64>, i: usize) {
        self.cells.entry(cell(p)).or_default().push(i);
    }

    /// The indices filed within one cell of `p`'s cell (every point within [`CELL_M`] of `p`).
    pub(super) fn near(&self, p: &Vector2<f64>) -> impl Iterator<Item = usize> + '_ {
        let (cx, cy) = cell(p);
        (-1..=1)
            .flat_map(move |dx| (-1..=1).map(move |dy| (cx + dx, cy + dy)))
            .filter_map(|c| self.cells.get(&c))
            .flatten()
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_within_a_cell_size_is_found_and_one_two_cells_off_is_not() {
        let mut g = CellGrid::default();
        g.insert(&Vector2::new(1.9, -0.1), 0);
        g.insert(&Vector2::new(6.5, 0.0), 1);
        let near: Vec<usize> = g.near(&Vector2::new(3.8, 1.5)).collect();
        assert_eq!(near, vec![0]);
    }
}

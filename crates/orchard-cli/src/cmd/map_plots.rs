//! The first paper's two mapping figures as PNG: its Figure 4 (the encoder-odometry path of
//! the mapping drive and each pass's raw landmark position: drift maps one post to several
//! places) and its Figure 8 (the map's landmarks as red circles over the true ones as blue
//! crosses, rows as grey lines).
//!
//! Text needs system fonts; when none can be loaded the figures are drawn without labels
//! rather than failing.

use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;

/// Figure size (px).
const SIZE: (u32, u32) = (1100, 800);
/// Marker radius of landmarks (px).
const MARKER_PX: i32 = 5;

type Pt = (f64, f64);

/// Equal-scale axis ranges holding every point, with a 5 % margin.
fn ranges<'a>(pts: impl Iterator<Item = &'a Pt>) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return (-1.0..1.0, -1.0..1.0);
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let aspect = SIZE.0 as f64 / SIZE.1 as f64;
    let half_h = (((x1 - x0) / aspect).max(y1 - y0) / 2.0).max(1.0) * 1.05;
    let half_w = half_h * aspect;
    (cx - half_w..cx + half_w, cy - half_h..cy + half_h)
}

fn draw(
    path: &Path,
    title: &str,
    text: bool,
    legend: SeriesLabelPosition,
    all: &[Pt],
    body: impl Fn(
        &mut ChartContext<
            '_,
            BitMapBackend<'_>,
            Cartesian2d<
                plotters::coord::types::RangedCoordf64,
                plotters::coord::types::RangedCoordf64,
            >,
        >,
    ) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let e = |err: &dyn std::fmt::Display| anyhow!("{}: {err}", path.display());
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (xr, yr) = ranges(all.iter());
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = b.build_cartesian_2d(xr, yr).map_err(|x| e(&x))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()
            .map_err(|x| e(&x))?;
    }
    body(&mut chart)?;
    if text {
        chart
            .configure_series_labels()
            .position(legend)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

fn with_fallback(f: impl Fn(bool) -> anyhow::Result<()>) -> anyhow::Result<()> {
    f(true).or_else(|_| f(false))
}

/// Figure 4: the odometry path (blue) and each pass's raw landmark position (red circles).
pub fn figure4(path: &Path, odometry: &[Pt], passes: &[Pt]) -> anyhow::Result<()> {
    let all: Vec<Pt> = odometry.iter().chain(passes).copied().collect();
    with_fallback(|text| {
        draw(
            path,
            "Encoder odometry of the mapping drive and raw landmark positions per pass",
            text,
            SeriesLabelPosition::LowerLeft,
            &all,
            |c| {
                let e = |err: &dyn std::fmt::Display| anyhow!("{}: {err}", path.display());
                c.draw_series(LineSeries::new(
                    odometry.iter().copied(),
                    BLUE.stroke_width(2),
                ))
                .map_err(|x| e(&x))?
                .label("odometry path")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
                c.draw_series(
                    passes
                        .iter()
                        .map(|&p| Circle::new(p, MARKER_PX, RED.stroke_width(2))),
                )
                .map_err(|x| e(&x))?
                .label("landmark, one per pass")
                .legend(|(x, y)| Circle::new((x + 10, y), MARKER_PX, RED.stroke_width(2)));
                Ok(())
            },
        )
    })
}

/// Figure 8: mapped landmarks (red circles) over the true ones (blue crosses), rows in grey.
pub fn figure8(
    path: &Path,
    title: &str,
    map: &[Pt],
    truth: &[Pt],
    rows: &[(Pt, Pt)],
) -> anyhow::Result<()> {
    let all: Vec<Pt> = map.iter().chain(truth).copied().collect();
    with_fallback(|text| {
        draw(
            path,
            title,
            text,
            SeriesLabelPosition::UpperMiddle,
            &all,
            |c| {
                let e = |err: &dyn std::fmt::Display| anyhow!("{}: {err}", path.display());
                let grey = RGBColor(150, 150, 150);
                c.draw_series(
                    rows.iter()
                        .map(|&(a, b)| PathElement::new(vec![a, b], grey.stroke_width(2))),
                )
                .map_err(|x| e(&x))?
                .label("row")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2))
                });
                c.draw_series(
                    truth
                        .iter()
                        .map(|&p| Cross::new(p, MARKER_PX + 1, BLUE.stroke_width(2))),
                )
                .map_err(|x| e(&x))?
                .label("true landmark")
                .legend(|(x, y)| Cross::new((x + 10, y), MARKER_PX + 1, BLUE.stroke_width(2)));
                c.draw_series(
                    map.iter()
                        .map(|&p| Circle::new(p, MARKER_PX + 2, RED.stroke_width(2))),
                )
                .map_err(|x| e(&x))?
                .label("mapped landmark")
                .legend(|(x, y)| Circle::new((x + 10, y), MARKER_PX + 2, RED.stroke_width(2)));
                Ok(())
            },
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_figures_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let (p4, p8) = (dir.path().join("f4.png"), dir.path().join("f8.png"));
        let odo: Vec<Pt> = (0..100)
            .map(|k| (k as f64, (k as f64 * 0.1).sin()))
            .collect();
        figure4(&p4, &odo, &[(10.0, 1.0), (11.0, 1.5)]).unwrap();
        figure8(
            &p8,
            "map",
            &[(0.0, 0.0), (110.0, 0.2)],
            &[(0.1, 0.0), (110.0, 0.0)],
            &[((0.0, 0.0), (110.0, 0.2))],
        )
        .unwrap();
        assert!(
            std::fs::metadata(&p4).unwrap().len() > 1000
                && std::fs::metadata(&p8).unwrap().len() > 1000
        );
    }
}

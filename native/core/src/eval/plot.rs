//! Line charts for the report (plotters, PNG). Text uses the system's sans-serif font.

use crate::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

pub struct Series {
    pub name: String,
    pub points: Vec<(f32, f32)>,
}

const PALETTE: [RGBColor; 6] = [RGBColor(214, 39, 40), RGBColor(31, 119, 180), RGBColor(44, 160, 44), RGBColor(255, 127, 14), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];

fn scaled_x(x: f32, log2_x: bool) -> f32 {
    if log2_x {
        x.max(1e-6).log2()
    } else {
        x
    }
}

/// A line chart with one line and markers per series; `log2_x` spaces x like latent sizes.
pub fn line_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series], log2_x: bool) -> Result<()> {
    let fx = |x: f32| scaled_x(x, log2_x);
    let all = || series.iter().flat_map(|s| s.points.iter().copied()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y1) = (f32::MAX, f32::MIN, 0.0f32);
    for (x, y) in all() {
        x0 = x0.min(fx(x));
        x1 = x1.max(fx(x));
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1) = (0.0, 1.0);
    }
    if x1 - x0 < 1e-6 {
        x1 = x0 + 1.0;
    }
    let y1 = if y1 > 0.0 { y1 * 1.1 } else { 1.0 };
    let tmp = path.with_extension("tmp.png");
    let drawn = draw_png(&tmp, path, title, x_label, y_label, series, log2_x, (x0, x1, y1));
    if drawn.is_err() {
        // Disk full or a drawing error: no half-drawn figure is left beside the report.
        let _ = std::fs::remove_file(&tmp);
    }
    drawn?;
    // plotters writes the file itself; move it into place so the figure appears atomically.
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[allow(clippy::too_many_arguments)]
fn draw_png(tmp: &Path, path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series], log2_x: bool, (x0, x1, y1): (f32, f32, f32)) -> Result<()> {
    let fx = |x: f32| scaled_x(x, log2_x);
    {
        let root = BitMapBackend::new(&tmp, (720, 440)).into_drawing_area();
        let draw = |e: &dyn std::fmt::Display| Error::format(path, None, format!("plot: {e}"));
        root.fill(&WHITE).map_err(|e| draw(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(x0 - 0.05 * (x1 - x0)..x1 + 0.05 * (x1 - x0), 0f32..y1)
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&|x| match () {
                _ if log2_x => format!("{:.0}", 2f32.powf(*x)),
                // Whole numbers (epochs, counts) without decimals.
                _ if (x - x.round()).abs() < 1e-3 => format!("{x:.0}"),
                _ => format!("{x:.2}"),
            })
            .draw()
            .map_err(|e| draw(&e))?;
        for (i, s) in series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f32, f32)> = s.points.iter().map(|&(x, y)| (fx(x), y)).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(|e| draw(&e))?
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled()))).map_err(|e| draw(&e))?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| draw(&e))?;
        root.present().map_err(|e| draw(&e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        let s = vec![
            Series { name: "model".into(), points: vec![(4.0, 3.0), (8.0, 2.0), (16.0, 1.5)] },
            Series { name: "PCA".into(), points: vec![(4.0, 4.0), (8.0, 3.0), (16.0, 1.0)] },
        ];
        line_chart(&path, "error", "n_id", "mm", &s, true).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!((img.width(), img.height()), (720, 440));
    }
}

//! The speed-against-accuracy chart: p99 depth error against time per changed
//! frame, one curve per method, one panel per scene (plotters).

use std::path::Path;

use nlst::bench::BenchRow;
use plotters::coord::Shift;
use plotters::prelude::*;

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans.LICENSE`):
/// bundled so the chart has text on a machine without fonts.
const FONT: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

/// Errors below this are drawn at it (a log axis has no zero).
const ERROR_FLOOR: f64 = 1e-7;

/// The methods drawn, in legend order, with their colours.
const SERIES: [(&str, RGBColor); 12] = [
    ("nlst_pc", RGBColor(120, 0, 200)),
    ("nlst_pc_newton", RGBColor(180, 120, 230)),
    ("nlst", RGBColor(200, 30, 30)),
    ("nlst_newton", RGBColor(240, 120, 40)),
    ("nlst_euler", RGBColor(150, 80, 20)),
    ("nlst_rk4", RGBColor(230, 60, 160)),
    ("nlst_euler_newton", RGBColor(120, 60, 30)),
    ("nlst_rk4_newton", RGBColor(170, 40, 120)),
    ("reduced", RGBColor(30, 90, 200)),
    ("inverse", RGBColor(60, 170, 220)),
    ("mesh", RGBColor(40, 150, 60)),
    ("undeformed", RGBColor(90, 90, 90)),
];

/// Writes `pareto.png` and `pareto.svg` into `dir`.
pub fn write(dir: &Path, rows: &[BenchRow]) -> Result<(), String> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| "bad bundled font")?;
    let scenes = scene_names(rows);
    let columns = 3.min(scenes.len().max(1));
    let grid = (scenes.len().div_ceil(columns) as u32, columns as u32);
    let (w, h) = (520 * grid.1, 420 * grid.0);

    let mut pixels = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        draw(&root, &scenes, rows, grid)?;
        root.present().map_err(|e| e.to_string())?;
    }
    let png = dir.join("pareto.png");
    image::RgbImage::from_raw(w, h, pixels)
        .ok_or("chart buffer size")?
        .save(&png)
        .map_err(|e| format!("{}: {e}", png.display()))?;

    let svg = dir.join("pareto.svg");
    let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
    draw(&root, &scenes, rows, grid)?;
    root.present().map_err(|e| format!("{}: {e}", svg.display()))
}

fn scene_names(rows: &[BenchRow]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        if !names.contains(&r.scene) {
            names.push(r.scene.clone());
        }
    }
    names
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    scenes: &[String],
    rows: &[BenchRow],
    grid: (u32, u32),
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    for (panel, scene) in root.split_evenly((grid.0 as usize, grid.1 as usize)).iter().zip(scenes) {
        let points: Vec<&BenchRow> = rows.iter().filter(|r| &r.scene == scene).collect();
        let x = |r: &BenchRow| r.changed_frame_ms().max(1e-3);
        let y = |r: &BenchRow| r.depth_err_p99.max(ERROR_FLOOR);
        let (x0, x1) = bounds(points.iter().map(|r| x(r)));
        let (y0, y1) = bounds(points.iter().map(|r| y(r)));
        let mut chart = ChartBuilder::on(panel)
            .caption(scene, ("sans-serif", 20))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("ms per changed frame (update + render)")
            .y_desc("p99 depth error / size")
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        for (method, colour) in SERIES {
            // Joined in the order of the knob (tolerance, step factor, resolution).
            let mut swept: Vec<(f64, (f64, f64))> = points
                .iter()
                .filter(|r| r.method == method)
                .map(|r| (r.knob.parse().unwrap_or(0.0), (x(r), y(r))))
                .collect();
            if swept.is_empty() {
                continue;
            }
            swept.sort_by(|a, b| a.0.total_cmp(&b.0));
            let series: Vec<(f64, f64)> = swept.into_iter().map(|p| p.1).collect();
            let style = ShapeStyle::from(colour).stroke_width(2);
            chart
                .draw_series(LineSeries::new(series.clone(), style))
                .map_err(err)?
                .label(method)
                .legend(move |(px, py)| PathElement::new(vec![(px, py), (px + 16, py)], style));
            chart.draw_series(series.iter().map(|&p| Circle::new(p, 3, style.filled()))).map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 11))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// A log-axis range around the values, padded by a factor of two.
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo.is_finite() && hi > 0.0 { (lo / 2.0, hi * 2.0) } else { (1e-3, 1.0) }
}

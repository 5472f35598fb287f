//! Pictures a person looks at: the hub's density over the map with trajectories and tree links
//! (Fig. 4c–f), P_k curves with a zoom (Fig. 4g–h), the channels' Hellinger affinities (Fig. 4i). Pure Rust, embedded font.

use std::path::Path;

use asn_search::filter_map::FilterMap;
use asn_search::grid::DensityGrid;
use plotters::prelude::*;

use crate::MonitorError;

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(227, 119, 194),
];

pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// Encodes the picture in memory and writes it whole: a PNG under its final name is always complete.
fn save(path: &Path, buf: Vec<u8>, w: u32, h: u32) -> Result<(), MonitorError> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| MonitorError::picture(path, e))?;
    asn_runtime::output::write_atomic(path, &png)?;
    Ok(())
}

fn plot_err<E: std::error::Error + Send + Sync + 'static>(e: E) -> MonitorError {
    MonitorError::Picture(Box::new(e))
}

/// The labels of a chart's series in a box at `at`, as every picture here draws them.
fn legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>, at: SeriesLabelPosition) -> Result<(), MonitorError>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(plot_err)
}

pub struct Snapshot<'a> {
    pub t_s: f64,
    pub map: &'a FilterMap,
    pub grid: &'a DensityGrid,
    pub names: &'a [String],
    pub trajectories: &'a [Vec<(f64, f64)>],
    pub links: &'a [(usize, usize)],
    pub hub: usize,
    /// In place of "<hub>'s estimate at t = …" (the prior).
    pub title: Option<String>,
    /// Where the person was detected, if they were by now.
    pub detection: Option<(f64, f64)>,
    /// Where the person really was at `t_s` (ground truth), when there is one.
    pub person: Option<(f64, f64)>,
}

/// Width of a snapshot's colour bar.
const BAR_PX: u32 = 115;

pub fn snapshot(path: &Path, s: &Snapshot) -> Result<(), MonitorError> {
    register_font();
    let g = s.map.geom;
    let scale = (900.0 / (g.width as f64 * g.resolution_m)).min(700.0 / (g.height as f64 * g.resolution_m));
    let (w, h) = (
        ((g.width as f64 * g.resolution_m) * scale) as u32 + 60 + BAR_PX,
        ((g.height as f64 * g.resolution_m) * scale) as u32 + 90,
    );
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let whole = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        whole.fill(&WHITE).map_err(plot_err)?;
        let (root, bar) = whole.split_horizontally(w - BAR_PX);
        let (x0, y0) = (g.origin_m[0], g.origin_m[1]);
        let (x1, y1) = (
            x0 + g.width as f64 * g.resolution_m,
            y0 + g.height as f64 * g.resolution_m,
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(
                s.title.clone().unwrap_or_else(|| {
                    format!(
                        "{}'s estimate at t = {:.0} s   (P_k = {:.3})",
                        s.names[s.hub],
                        s.t_s,
                        s.grid.pk()
                    )
                }),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(25)
            .y_label_area_size(30)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        let peak = s.grid.cells().iter().cloned().fold(0.0f32, f32::max).max(1e-30);
        let res = g.resolution_m;
        let cells = (0..g.len()).map(|i| {
            let (c, r) = (i % g.width, i / g.width);
            let (cx, cy) = (x0 + c as f64 * res, y0 + r as f64 * res);
            let colour = if s.map.is_blocked(c, r) {
                RGBColor(30, 30, 30)
            } else {
                let v = (s.grid.cells()[i] / peak).sqrt() as f64;
                let hot = ViridisRGB::get_color(v);
                RGBColor(hot.0, hot.1, hot.2)
            };
            Rectangle::new([(cx, cy), (cx + res, cy + res)], colour.filled())
        });
        chart.draw_series(cells).map_err(plot_err)?;
        colour_bar(&bar, peak as f64 / (res * res))?;
        for &(a, b) in s.links {
            if let (Some(pa), Some(pb)) = (s.trajectories[a].last(), s.trajectories[b].last()) {
                chart
                    .draw_series(LineSeries::new([*pa, *pb], RGBColor(80, 140, 255).stroke_width(2)))
                    .map_err(plot_err)?;
            }
        }
        for (i, tr) in s.trajectories.iter().enumerate() {
            let c = colour(i);
            chart
                .draw_series(LineSeries::new(tr.iter().cloned(), WHITE.stroke_width(3)))
                .map_err(plot_err)?;
            chart
                .draw_series(LineSeries::new(tr.iter().cloned(), c.stroke_width(2)))
                .map_err(plot_err)?
                .label(s.names[i].clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], c.filled()));
            if let Some(&p) = tr.last() {
                chart
                    .draw_series([Circle::new(p, 6, c.filled()), Circle::new(p, 6, WHITE.stroke_width(1))])
                    .map_err(plot_err)?;
            }
        }
        if let Some(p) = s.person {
            let magenta = RGBColor(255, 40, 200);
            chart
                .draw_series([
                    Circle::new(p, 7, WHITE.stroke_width(4)),
                    Circle::new(p, 7, magenta.stroke_width(2)),
                ])
                .map_err(plot_err)?
                .label("person (ground truth)")
                .legend(move |(x, y)| Circle::new((x + 7, y), 4, magenta.stroke_width(2)));
        }
        if let Some(p) = s.detection {
            let red = RGBColor(230, 30, 30);
            chart
                .draw_series([Cross::new(p, 9, red.stroke_width(3))])
                .map_err(plot_err)?
                .label("detection")
                .legend(move |(x, y)| Cross::new((x + 7, y), 5, red.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        whole.present().map_err(plot_err)?;
    }
    save(path, buf, w, h)
}

/// The snapshots' colour scale: viridis over the square root of the density, from 0 to `peak`
/// (per m²), labelled in density.
fn colour_bar<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>, peak: f64) -> Result<(), MonitorError>
where
    DB::ErrorType: 'static,
{
    let peak = if peak.is_finite() && peak > 0.0 { peak } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption("density [1/m²]", ("sans-serif", 12))
        .margin_top(40)
        .margin_bottom(35)
        .margin_right(8)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..1.0, 0.0..peak)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.2e}"))
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(plot_err)?;
    let steps = 100;
    chart
        .draw_series((0..steps).map(|k| {
            let (a, b) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
            let c = ViridisRGB::get_color(a);
            // The colour is √(density / peak): the band of colour a spans densities a² … b².
            Rectangle::new(
                [(0.0, a * a * peak), (1.0, b * b * peak)],
                RGBColor(c.0, c.1, c.2).filled(),
            )
        }))
        .map_err(plot_err)?;
    Ok(())
}

/// What a plot adds to its curves: a reference curve drawn in black, and time windows shaded grey
/// (radio outages, robots lost until the tree re-formed).
#[derive(Default)]
pub struct Marks<'a> {
    pub reference: Option<(&'a str, &'a [(f64, f64)])>,
    pub shaded: &'a [(f64, f64)],
    /// A level drawn across (a threshold), with its label.
    pub level: Option<(&'a str, f64)>,
    /// Instants marked on each series, in its colour (a node's sends).
    pub points: &'a [Vec<(f64, f64)>],
    /// The x axis' name, when it is not time.
    pub x_desc: Option<&'a str>,
}

/// One curve per node over time, with a zoomed panel of the last part when `zoom_from_s` is given.
pub fn curves(
    path: &Path,
    title: &str,
    y_desc: &str,
    names: &[String],
    series: &[Vec<(f64, f64)>],
    zoom_from_s: Option<f64>,
    marks: &Marks,
) -> Result<(), MonitorError> {
    register_font();
    let (w, h) = (1000u32, 460u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let panels = if zoom_from_s.is_some() {
            root.split_evenly((1, 2))
        } else {
            vec![root.clone()]
        };
        for (k, area) in panels.iter().enumerate() {
            let t_max = series.iter().flat_map(|s| s.last().map(|p| p.0)).fold(1.0, f64::max);
            let t_min = if k == 1 { zoom_from_s.unwrap_or(0.0) } else { 0.0 };
            let reference = marks.reference.map_or(&[][..], |r| r.1);
            let level = marks.level.map(|l| (t_min, l.1));
            let pts = || {
                series
                    .iter()
                    .flatten()
                    .chain(reference)
                    .chain(level.iter())
                    .filter(|p| p.0 >= t_min && p.1.is_finite())
            };
            let y_lo = pts().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let y_hi = pts().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
            let (y_lo, y_hi) = if y_lo.is_finite() && y_hi > y_lo {
                (y_lo, y_hi + 0.02 * (y_hi - y_lo))
            } else {
                (y_lo.min(0.0) - 0.01, y_hi.max(0.0) + 0.01)
            };
            let caption = if k == 1 {
                format!("{title} (zoom)")
            } else {
                title.to_string()
            };
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(30)
                .y_label_area_size(55)
                .build_cartesian_2d(t_min..t_max, y_lo..y_hi)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc(marks.x_desc.unwrap_or("t [s]"))
                .y_desc(y_desc)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(plot_err)?;
            let grey = RGBColor(200, 200, 200).mix(0.5);
            chart
                .draw_series(
                    marks
                        .shaded
                        .iter()
                        .filter(|w| w.1 >= t_min)
                        .map(|&(a, b)| Rectangle::new([(a.max(t_min), y_lo), (b.min(t_max), y_hi)], grey.filled())),
                )
                .map_err(plot_err)?;
            if let Some((label, v)) = marks.level {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(t_min, v), (t_max, v)],
                        6,
                        4,
                        RGBColor(120, 120, 120).stroke_width(1),
                    ))
                    .map_err(plot_err)?
                    .label(label)
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 14, y)], RGBColor(120, 120, 120)));
            }
            for (i, pts) in marks.points.iter().enumerate() {
                let c = colour(i);
                chart
                    .draw_series(
                        pts.iter()
                            .filter(|p| p.0 >= t_min && p.1.is_finite())
                            .map(|&p| TriangleMarker::new(p, 5, c.filled())),
                    )
                    .map_err(plot_err)?;
            }
            if let Some((label, r)) = marks.reference {
                chart
                    .draw_series(LineSeries::new(
                        r.iter().filter(|p| p.0 >= t_min && p.1.is_finite()).cloned(),
                        BLACK.stroke_width(1),
                    ))
                    .map_err(plot_err)?
                    .label(label)
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 14, y)], BLACK));
            }
            for (i, s) in series.iter().enumerate() {
                let c = colour(i);
                chart
                    .draw_series(LineSeries::new(
                        s.iter().filter(|p| p.0 >= t_min && p.1.is_finite()).cloned(),
                        c.stroke_width(2),
                    ))
                    .map_err(plot_err)?
                    .label(names[i].clone())
                    .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], c.filled()));
            }
            legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        root.present().map_err(plot_err)?;
    }
    save(path, buf, w, h)
}

/// One band per series over time: `(t, mean, low, high)` drawn as the mean's line over a pale band
/// from low to high (an evaluation's runs over seeds).
pub fn bands(
    path: &Path,
    title: &str,
    y_desc: &str,
    names: &[String],
    series: &[Vec<(f64, f64, f64, f64)>],
) -> Result<(), MonitorError> {
    register_font();
    let (w, h) = (800u32, 480u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let t_max = series.iter().flat_map(|s| s.last().map(|p| p.0)).fold(1.0, f64::max);
        let y_hi = series
            .iter()
            .flatten()
            .map(|p| p.3)
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_max, 0.0..(y_hi * 1.02).max(0.01))
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(y_desc)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        for (i, s) in series.iter().enumerate() {
            let c = colour(i);
            let outline: Vec<(f64, f64)> = s
                .iter()
                .map(|p| (p.0, p.2))
                .chain(s.iter().rev().map(|p| (p.0, p.3)))
                .filter(|p| p.1.is_finite())
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, c.mix(0.18).filled())))
                .map_err(plot_err)?;
            chart
                .draw_series(LineSeries::new(s.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))
                .map_err(plot_err)?
                .label(names.get(i).cloned().unwrap_or_default())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(plot_err)?;
    }
    save(path, buf, w, h)
}

/// The detection model's p(D) over range, straight ahead and at two bearings past the full cone
/// (the paper's Fig. 3).
pub fn detection_model(path: &Path, m: &asn_search::detection::DetectionModel) -> Result<(), MonitorError> {
    let past = |k: f64| m.bearing_full_rad + k * (m.bearing_max_rad - m.bearing_full_rad);
    let bearings = [0.0, past(0.5), past(0.85)];
    let names: Vec<String> = bearings
        .iter()
        .map(|b| format!("bearing {:.0}°", b.to_degrees()))
        .collect();
    let r_end = 1.2 * m.range_max_m;
    let series: Vec<Vec<(f64, f64)>> = bearings
        .iter()
        .map(|&b| {
            (0..=240)
                .map(|k| {
                    let r = r_end * k as f64 / 240.0;
                    (r, m.likelihood(r, b))
                })
                .collect()
        })
        .collect();
    curves(
        path,
        "Detection model p(D) over range",
        "p(D)",
        &names,
        &series,
        None,
        &Marks {
            x_desc: Some("range [m]"),
            ..Default::default()
        },
    )
}

/// A named curve of (x, y) points; `true` draws it dashed, as a bound rather than a measurement.
pub type Curve = (String, Vec<(f64, f64)>, bool);

/// One line with markers per series on log–log axes (a benchmark's cost against a size); a dashed
/// series is a bound rather than a measurement.
pub fn log_log(path: &Path, title: &str, (x_desc, y_desc): (&str, &str), series: &[Curve]) -> Result<(), MonitorError> {
    register_font();
    let (w, h) = (900u32, 560u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let pts = || {
        series
            .iter()
            .flat_map(|s| &s.1)
            .filter(|p| p.0 > 0.0 && p.1 > 0.0 && p.0.is_finite() && p.1.is_finite())
    };
    let span = |v: Vec<f64>| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi >= lo {
            (lo / 1.5, hi * 1.5)
        } else {
            (1.0, 10.0)
        }
    };
    let (x_lo, x_hi) = span(pts().map(|p| p.0).collect());
    let (y_lo, y_hi) = span(pts().map(|p| p.1).collect());
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo..y_hi).log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_label_formatter(&|x| short(*x))
            .y_label_formatter(&|y| short(*y))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        for (i, (name, s, dashed)) in series.iter().enumerate() {
            let c = if *dashed { BLACK } else { colour(i) };
            let line: Vec<(f64, f64)> = s.iter().copied().filter(|p| p.0 > 0.0 && p.1 > 0.0).collect();
            let drawn = if *dashed {
                chart.draw_series(DashedLineSeries::new(line.clone(), 8, 5, c.stroke_width(2)))
            } else {
                chart.draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))
            };
            drawn
                .map_err(plot_err)?
                .label(name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], c.filled()));
            chart
                .draw_series(line.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(plot_err)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(plot_err)?;
    }
    save(path, buf, w, h)
}

/// An axis label without trailing zeros: 0.1, 10, 1000, 1e6.
fn short(v: f64) -> String {
    match v.abs() {
        a if a >= 1e5 => format!("{v:.0e}"),
        a if a >= 1.0 => format!("{v:.0}"),
        _ => format!("{v}"),
    }
}

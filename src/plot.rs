//! The sweep's chart, `sweep.png`: error against time on log-log axes, in
//! two panels, one curve per mode and depth, each point labelled with its
//! spp, and Mitsuba's curve when given.
//!
//! - Above, the RMSE: the 1/√time slope of unbiased Monte Carlo, the local
//!   model's bias (where its curve goes flat) and the reference's own noise
//!   when known.
//! - Below, the robust relMSE (relMSE without the largest 0.01 % of pixel
//!   errors), in which the Pareto front and the target are measured: the
//!   1/time slope of unbiased Monte Carlo, the Pareto front's renders ringed
//!   in black, and `--target-error` as a horizontal line with its label and
//!   the least model that reaches it.
//!
//! Drawn with plotters into an RGB buffer; its text uses the bundled DejaVu
//! Sans (`font.rs`), as every other picture's does.

use crate::canvas::Canvas;
use crate::font::DEJAVU_SANS;
use crate::sweep::{MitsubaPoint, SweepPoint, SweepReport};
use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::sync::Once;

pub const CHART_WIDTH: u32 = 1280;
pub const CHART_HEIGHT: u32 = 1560;

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, DEJAVU_SANS)
            .unwrap_or_else(|_| {
                panic!("the bundled font assets/fonts/DejaVuSans.ttf is a valid TrueType font")
            });
    });
}

/// Colours: the local model red, the global depths blue, green, purple, …;
/// a curve of the Sobol sampler takes its independent twin's colour, dashed.
fn group_colour(index: usize, local: bool) -> RGBColor {
    const GLOBAL: [RGBColor; 5] = [
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
    ];
    if local {
        RGBColor(214, 39, 40)
    } else {
        GLOBAL[index % GLOBAL.len()]
    }
}

/// The chart as an RGB canvas of CHART_WIDTH × CHART_HEIGHT.
pub fn sweep_chart(report: &SweepReport) -> Canvas {
    register_font();
    let mut canvas = Canvas::new(CHART_WIDTH, CHART_HEIGHT, [255, 255, 255]);
    draw(report, &mut canvas.rgb).expect("drawing into a memory buffer cannot fail");
    canvas
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// The two panels' errors.
#[derive(Clone, Copy, PartialEq)]
enum Panel {
    Rmse,
    Robust,
}

impl Panel {
    fn of(self, p: &SweepPoint) -> f64 {
        match self {
            Panel::Rmse => p.rmse,
            Panel::Robust => p.robust_relmse,
        }
    }

    fn of_mitsuba(self, m: &MitsubaPoint) -> Option<f64> {
        match self {
            Panel::Rmse => Some(m.error),
            Panel::Robust => m.robust_relmse,
        }
    }
}

fn draw(report: &SweepReport, buffer: &mut [u8]) -> DrawResult {
    let root = BitMapBackend::with_buffer(buffer, (CHART_WIDTH, CHART_HEIGHT)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(CHART_HEIGHT * 11 / 20);
    draw_panel(report, &top, Panel::Rmse)?;
    draw_panel(report, &bottom, Panel::Robust)?;
    root.present()?;
    Ok(())
}

fn draw_panel(
    report: &SweepReport,
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    panel: Panel,
) -> DrawResult {
    let target = report.target.as_ref().filter(|_| panel == Panel::Robust);
    // Axis ranges over everything drawn (positive values only: log axes).
    let mut xs: Vec<f64> = report.points.iter().map(|p| p.seconds).collect();
    xs.extend(report.mitsuba.iter().map(|m| m.seconds));
    let mut ys: Vec<f64> = report.points.iter().map(|p| panel.of(p)).collect();
    ys.extend(report.mitsuba.iter().filter_map(|m| panel.of_mitsuba(m)));
    if panel == Panel::Rmse {
        ys.extend(
            report
                .curves
                .iter()
                .filter(|c| c.mode == "local")
                .map(|c| c.bias_rmse),
        );
        ys.extend(report.reference.noise_rmse);
    }
    ys.extend(target.map(|t| t.error));
    let positive = |v: &Vec<f64>| {
        v.iter()
            .copied()
            .filter(|x| *x > 0.0 && x.is_finite())
            .collect::<Vec<f64>>()
    };
    let (xs, ys) = (positive(&xs), positive(&ys));
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(0.0, f64::max);
        if lo.is_finite() && hi > 0.0 {
            (lo / 1.5, hi * 1.5)
        } else {
            (1e-3, 1.0)
        }
    };
    let (x0, x1) = range(&xs);
    let (y0, y1) = range(&ys);
    let ((x_labelled, x_grid), (y_labelled, y_grid)) = (log_ticks(x0, x1), log_ticks(y0, y1));

    let reference = match (report.reference.spp, report.reference.max_depth) {
        (Some(n), Some(d)) => format!(
            "illum global, {}, {n} spp",
            crate::sweep::reference::depth_words(d)
        ),
        _ => short_name(&report.reference.path),
    };
    let unverified = if report.reference_check.verified {
        ""
    } else {
        " (its noise unknown: unverified)"
    };
    let title = match panel {
        Panel::Rmse => format!(
            "speed against error: {} ({}×{}), reference {reference}{unverified}",
            short_name(&report.scene),
            report.width,
            report.height,
        ),
        Panel::Robust => {
            "robust relMSE (the largest 0.01 % of pixel errors left out), Pareto front ringed"
                .to_string()
        }
    };
    let y_desc = match panel {
        Panel::Rmse => "RMSE against the reference (log)",
        Panel::Robust => "robust relMSE against the reference (log)",
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(84)
        .build_cartesian_2d(
            (x0..x1)
                .log_scale()
                .with_key_points(x_labelled)
                .with_light_points(x_grid),
            (y0..y1)
                .log_scale()
                .with_key_points(y_labelled)
                .with_light_points(y_grid),
        )?;
    chart
        .configure_mesh()
        .x_desc("wall-clock seconds (log)")
        .y_desc(y_desc)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .x_label_formatter(&|v| format_number(*v))
        .y_label_formatter(&|v| format_number(*v))
        .draw()?;

    // Each curve, with its spp on its points.
    let mut groups: Vec<(&str, Option<i32>)> = Vec::new();
    let mut slope_anchor: Option<((f64, f64), f64)> = None;
    let mut bias_drawn = false;
    for curve in &report.curves {
        let local = curve.mode == "local";
        let group = (curve.mode, curve.max_depth);
        if !groups.contains(&group) {
            groups.push(group);
        }
        let global_index = groups
            .iter()
            .filter(|g| g.0 == "global")
            .position(|g| *g == group)
            .unwrap_or(0);
        let colour = group_colour(global_index, local);
        let dashed = curve.sampler != "independent";
        let pts: Vec<&SweepPoint> = report
            .points
            .iter()
            .filter(|p| p.curve == curve.label && panel.of(p) > 0.0)
            .collect();
        let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.seconds, panel.of(p))).collect();
        if dashed {
            chart
                .draw_series(DashedLineSeries::new(
                    line.clone(),
                    7,
                    5,
                    colour.stroke_width(3),
                ))?
                .label(curve.label.clone())
                .legend(move |(x, y)| {
                    plotters::element::DashedPathElement::new(
                        vec![(x, y), (x + 24, y)],
                        7,
                        5,
                        colour.stroke_width(3),
                    )
                });
        } else {
            chart
                .draw_series(LineSeries::new(line.clone(), colour.stroke_width(3)))?
                .label(curve.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                });
        }
        // A dot, its spp just above and to the right of it.
        chart.draw_series(pts.iter().map(|p| {
            EmptyElement::at((p.seconds, panel.of(p)))
                + Circle::new((0, 0), 5, colour.filled())
                + Text::new(
                    p.spp.to_string(),
                    (6, -18),
                    ("sans-serif", 14).into_font().color(&colour),
                )
        }))?;
        // The slope line goes through the least biased global curve.
        if !local && !line.is_empty() && slope_anchor.is_none_or(|(_, bias)| curve.bias_rmse < bias)
        {
            slope_anchor = Some((line[line.len() / 2], curve.bias_rmse));
        }
        if panel == Panel::Rmse && local && curve.bias_rmse > 0.0 && !bias_drawn {
            bias_drawn = true;
            let flat = match curve.flattens_at_spp {
                Some(n) => format!(", flat from {n} spp"),
                None => String::new(),
            };
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x0, curve.bias_rmse), (x1, curve.bias_rmse)],
                    10,
                    6,
                    colour.stroke_width(2),
                ))?
                .label(format!(
                    "local model's bias: RMSE {}{flat}",
                    format_number(curve.bias_rmse)
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(2))
                });
            if let Some(p) = curve
                .flattens_at_spp
                .and_then(|n| pts.iter().find(|p| p.spp == n))
            {
                chart.draw_series(std::iter::once(Circle::new(
                    (p.seconds, p.rmse),
                    11,
                    colour.stroke_width(2),
                )))?;
            }
        }
    }

    // Monte Carlo's 1/√time (RMSE; 1/time in relMSE, a squared error)
    // through the middle of the least biased global curve.
    if let Some(((tx, ty), _)) = slope_anchor {
        let power = match panel {
            Panel::Rmse => -0.5,
            Panel::Robust => -1.0,
        };
        let at = |x: f64| ty * (x / tx).powf(power);
        let grey = RGBColor(110, 110, 110);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, at(x0)), (x1, at(x1))],
                4,
                6,
                grey.stroke_width(2),
            ))?
            .label(match panel {
                Panel::Rmse => "∝ 1/√time (unbiased Monte Carlo)",
                Panel::Robust => "∝ 1/time (unbiased Monte Carlo)",
            })
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(2))
            });
    }
    if let Some(noise) = report
        .reference
        .noise_rmse
        .filter(|n| *n > 0.0 && panel == Panel::Rmse)
    {
        let grey = RGBColor(120, 120, 120);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, noise), (x1, noise)],
                2,
                4,
                grey.stroke_width(2),
            ))?
            .label(format!(
                "the reference's own noise: RMSE {}",
                format_number(noise)
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(1))
            });
    }

    // Mitsuba's curve (in the lower panel only when its CSV has the robust relMSE).
    let mitsuba: Vec<(f64, f64, u32)> = report
        .mitsuba
        .iter()
        .filter_map(|p| Some((p.seconds, panel.of_mitsuba(p)?, p.spp)))
        .filter(|p| p.1 > 0.0)
        .collect();
    if !mitsuba.is_empty() {
        let m: Vec<(f64, f64)> = mitsuba.iter().map(|p| (p.0, p.1)).collect();
        let variant = report.mitsuba[0].variant.clone();
        chart
            .draw_series(DashedLineSeries::new(
                m.clone(),
                12,
                5,
                BLACK.stroke_width(2),
            ))?
            .label(format!("Mitsuba 3 ({variant})"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(2)));
        chart.draw_series(mitsuba.iter().map(|&(seconds, error, spp)| {
            EmptyElement::at((seconds, error))
                + TriangleMarker::new((0, 0), 6, BLACK.filled())
                + Text::new(
                    spp.to_string(),
                    (7, 4),
                    ("sans-serif", 14).into_font().color(&BLACK),
                )
        }))?;
    }

    if panel == Panel::Robust {
        draw_front_and_target(report, &mut chart, (x0, x1))?;
    }

    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .label_font(("sans-serif", 16))
        .draw()?;
    Ok(())
}

type LogChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<WithKeyPoints<LogCoord<f64>>, WithKeyPoints<LogCoord<f64>>>,
>;

/// The lower panel's Pareto front (its renders ringed in black, joined by a
/// thin line) and the target error (a horizontal line, labelled with the
/// least model that reaches it).
fn draw_front_and_target<'a>(
    report: &SweepReport,
    chart: &mut LogChart<'a, 'a>,
    (x0, x1): (f64, f64),
) -> DrawResult {
    let front: Vec<(f64, f64)> = report
        .pareto_front
        .iter()
        .filter(|p| p.robust_relmse > 0.0)
        .map(|p| (p.seconds, p.robust_relmse))
        .collect();
    if !front.is_empty() {
        let ring = BLACK.stroke_width(2);
        chart
            .draw_series(LineSeries::new(
                front.clone(),
                BLACK.mix(0.35).stroke_width(1),
            ))?
            .label("Pareto front: no render is both faster and closer")
            .legend(move |(x, y)| EmptyElement::at((x + 12, y)) + Circle::new((0, 0), 9, ring));
        chart.draw_series(front.iter().map(|&p| Circle::new(p, 10, ring)))?;
    }
    if let Some(t) = &report.target {
        let orange = RGBColor(230, 120, 0);
        let reached = match &t.cheapest {
            Some(c) => format!("{}, {} spp, {} s", c.curve, c.spp, format_number(c.seconds)),
            None => "no render reaches it".into(),
        };
        chart
            .draw_series(LineSeries::new(
                vec![(x0, t.error), (x1, t.error)],
                orange.stroke_width(2),
            ))?
            .label(format!(
                "target robust relMSE {}: least model {reached}",
                format_number(t.error)
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], orange.stroke_width(2))
            });
        // Its label just above the line, at the left.
        chart.draw_series(std::iter::once(
            EmptyElement::at((x0, t.error))
                + Text::new(
                    format!("target {}", format_number(t.error)),
                    (8, -22),
                    ("sans-serif", 18).into_font().color(&orange),
                ),
        ))?;
        if let Some(c) = &t.cheapest {
            chart.draw_series(std::iter::once(Circle::new(
                (c.seconds, c.robust_relmse),
                15,
                orange.stroke_width(3),
            )))?;
        }
    }
    Ok(())
}

fn short_name(path: &str) -> String {
    std::path::Path::new(path)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.to_string())
}

/// A log axis from `lo` to `hi`: labels at 1, 2 and 5 × 10^k, grid lines at
/// every 1…9 × 10^k (only 1 × 10^k when the axis spans more than 4 decades).
fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let (first, last) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let dense = last - first <= 4;
    let (mut labelled, mut grid) = (Vec::new(), Vec::new());
    for k in first..=last {
        let decade = 10f64.powi(k);
        for m in 1..=9 {
            let v = m as f64 * decade;
            if v < lo || v > hi {
                continue;
            }
            if m == 1 || (dense && (m == 2 || m == 5)) {
                labelled.push(v);
            } else if dense {
                grid.push(v);
            }
        }
    }
    (labelled, grid)
}

/// Axis labels: 0.001, 0.25, 3, 1.2e-5.
fn format_number(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if !(1e-3..1e4).contains(&v.abs()) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_on_the_axes() {
        assert_eq!(format_number(0.25), "0.25");
        assert_eq!(format_number(3.0), "3");
        assert_eq!(format_number(0.0012), "0.0012");
        assert_eq!(format_number(0.00002), "2.0e-5");
    }

    #[test]
    fn log_axes_label_one_two_five() {
        let (labelled, grid) = log_ticks(0.015, 0.6);
        assert_eq!(labelled.len(), 5, "{labelled:?}"); // 0.02 0.05 0.1 0.2 0.5
        assert!((labelled[0] - 0.02).abs() < 1e-12 && (labelled[4] - 0.5).abs() < 1e-12);
        assert_eq!(grid.len(), 8, "{grid:?}"); // 0.03 0.04 0.06 0.07 0.08 0.09 0.3 0.4
        let (labelled, grid) = log_ticks(1e-6, 1e3);
        assert_eq!(labelled.len(), 10);
        assert!(grid.is_empty());
    }
}

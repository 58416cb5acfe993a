//! The learning-curve figures of `bbk-cli experiment`, in the style of the paper's Figures 1–4.
//!
//! One figure per domain, two panels sharing the episode axis: (a) the mean executed return per
//! episode and (b) the mean best return so far, each over its 95 % interval band. The bands are
//! clipped to the domain's possible range of returns (`bbk_envs::EnvSpec::return_range`), and each
//! panel's y-axis is set by the means and the clipped bands, so an interval's impossible tail (a t
//! interval of 3 runs reaching −1200 on cart-pole) sets neither the band nor the scale. Methods differ
//! in colour (Okabe–Ito), dash pattern and marker ([`style`]), so that they can be told apart in
//! greyscale and when their curves coincide; the legend is a column of its own right of the panels.
//!
//! The SVG is drawn with plotters; PNG and PDF are that SVG rendered with the embedded DejaVu Sans
//! ([`render`]). The same curves give the same bytes in every format.

pub mod render;
pub mod style;

use std::path::Path;

use anyhow::{Context, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

pub use render::{FigureFormat, FigureSize};
use style::{Marker, MethodStyle, method_style, tick_label};

use crate::output::write_atomically;
use crate::stats::Interval;

/// One panel's curve of one method: per episode (1, 2, …) the mean and the 95 % interval's bounds
/// (NaN when unknown, as with one run).
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Mean per episode.
    pub mean: Vec<f64>,
    /// Lower bound of the 95 % interval per episode.
    pub low: Vec<f64>,
    /// Upper bound of the 95 % interval per episode.
    pub high: Vec<f64>,
}

impl From<&[Interval]> for Series {
    fn from(intervals: &[Interval]) -> Self {
        Series {
            mean: intervals.iter().map(|i| i.mean).collect(),
            low: intervals.iter().map(|i| i.low).collect(),
            high: intervals.iter().map(|i| i.high).collect(),
        }
    }
}

/// One method's curves.
#[derive(Debug, Clone)]
pub struct Curve<'a> {
    /// The method's name, as the legend shows it.
    pub method: &'a str,
    /// The return of the episode executed, per episode (panel a).
    pub executed: Series,
    /// The best return so far, per episode (panel b).
    pub best: Series,
}

/// Everything one figure shows.
#[derive(Debug, Clone)]
pub struct Figure<'a> {
    /// The domain's name, in the title.
    pub env: &'a str,
    /// The runs each mean is over.
    pub runs: usize,
    /// `(lowest, highest)` possible return: bands are clipped to it.
    pub return_range: (f64, f64),
    /// One entry per method, in legend order.
    pub curves: Vec<Curve<'a>>,
}

/// The interval `[low, high]` clipped to `range`, or `None` when a bound is unknown (NaN). A mean is
/// never clipped: it cannot leave the range of the returns it averages.
pub fn clip_band(low: f64, high: f64, range: (f64, f64)) -> Option<(f64, f64)> {
    (low.is_finite() && high.is_finite())
        .then(|| (low.clamp(range.0, range.1), high.clamp(range.0, range.1)))
}

/// Writes `figure` as `DIR/<env>.<ext>` in each of `formats`, atomically, and returns the file names.
///
/// # Errors
/// Drawing and rendering failures (none expected) and failures to write.
pub fn write_figures(
    dir: &Path,
    figure: &Figure<'_>,
    formats: &[FigureFormat],
    size: FigureSize,
) -> anyhow::Result<Vec<String>> {
    let svg = learning_curves_svg(figure, size)?;
    let mut names = Vec::with_capacity(formats.len());
    for &format in formats {
        let name = format!("{}.{}", figure.env, format.extension());
        let bytes = render::encode(&svg, format)
            .with_context(|| format!("rendering {}", dir.join(&name).display()))?;
        write_atomically(dir, &name, &bytes)
            .with_context(|| format!("writing {}", dir.join(&name).display()))?;
        names.push(name);
    }
    Ok(names)
}

/// The figure's SVG text at `size`.
///
/// # Errors
/// Drawing errors of plotters (none are expected when drawing to a string).
pub fn learning_curves_svg(figure: &Figure<'_>, size: FigureSize) -> anyhow::Result<String> {
    let env = figure.env;
    let draw_error = |e: &dyn std::fmt::Display| anyhow!("drawing the {env} figure: {e}");
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (size.width, size.height)).into_drawing_area();
        draw(&root, figure, size).map_err(|e| draw_error(&e))?;
        root.present().map_err(|e| draw_error(&e))?;
    }
    Ok(svg)
}

/// Pixels of the default 960 × 720 figure, scaled to the figure at hand.
#[derive(Debug, Clone, Copy)]
struct Scale(f64);

impl Scale {
    fn of(size: FigureSize) -> Self {
        let default = FigureSize::default();
        Scale(
            (f64::from(size.width) / f64::from(default.width))
                .min(f64::from(size.height) / f64::from(default.height)),
        )
    }
    fn px(self, pixels: f64) -> i32 {
        (pixels * self.0).round() as i32
    }
    fn width(self, pixels: f64) -> u32 {
        (pixels * self.0).round().max(1.0) as u32
    }
    /// A font of `pixels` on screen (plotters writes `font-size` as its size / 1.24).
    fn font(self, pixels: f64) -> f64 {
        pixels * self.0 * 1.24
    }
}

type Result<T> = std::result::Result<T, DrawingAreaErrorKind<std::io::Error>>;
type Area<'b> = DrawingArea<SVGBackend<'b>, Shift>;

const FONT: &str = "sans-serif";
/// The most episodes the x-axis counts (in tenths of an episode, within `i32`).
const MAX_AXIS_EPISODES: usize = (i32::MAX / 16) as usize;
const TEXT: RGBColor = RGBColor(0x20, 0x20, 0x20);

fn draw(root: &Area<'_>, figure: &Figure<'_>, size: FigureSize) -> Result<()> {
    let s = Scale::of(size);
    root.fill(&WHITE)?;
    let band_note = if figure.runs > 1 {
        format!("mean and 95 % interval over {} runs", figure.runs)
    } else {
        "one run".to_string()
    };
    let (title, body) = root.split_vertically(s.px(40.0));
    title.draw(&Text::new(
        format!("{}: {band_note}", figure.env),
        (s.px(16.0), s.px(22.0)),
        TextStyle::from((FONT, s.font(19.0)).into_font())
            .color(&TEXT)
            .pos(Pos::new(HPos::Left, VPos::Center)),
    ))?;
    // The legend's column: a line sample, a gap and the longest name (DejaVu Sans averages about
    // 0.6 em per character).
    let longest = figure
        .curves
        .iter()
        .map(|c| c.method.chars().count())
        .max()
        .unwrap_or(0)
        .max(12);
    let legend_width = s.px(72.0 + 0.62 * 14.0 * longest as f64);
    let (panels, legend) = body.split_horizontally(size.width as i32 - legend_width);
    let (upper, lower) = panels.split_vertically(panels.dim_in_pixel().1 as i32 * 47 / 100);
    let episodes = figure
        .curves
        .iter()
        .map(|c| c.executed.mean.len().max(c.best.mean.len()))
        .max()
        .unwrap_or(1)
        .max(1);
    let styles: Vec<MethodStyle> = (0..figure.curves.len()).map(method_style).collect();
    // The lower panel (best so far) carries the episode axis's title.
    let panel = |area: &Area<'_>, caption: &str, best: bool| {
        let series: Vec<&Series> = figure
            .curves
            .iter()
            .map(|c| if best { &c.best } else { &c.executed })
            .collect();
        draw_panel(
            root,
            area,
            caption,
            &series,
            &styles,
            figure.return_range,
            episodes,
            best,
            s,
        )
    };
    panel(&upper, "(a) executed return per episode", false)?;
    panel(&lower, "(b) best return so far", true)?;
    draw_legend(&legend, figure, &styles, s)
}

/// The y-axis range of a panel: the means and the clipped bands, with 4 % room above and below (a
/// flat curve gets ±1).
fn y_range(series: &[&Series], range: (f64, f64)) -> (f64, f64) {
    let mut values = Vec::new();
    for s in series {
        values.extend(s.mean.iter().copied().filter(|v| v.is_finite()));
        for (&low, &high) in s.low.iter().zip(&s.high) {
            if let Some((low, high)) = clip_band(low, high, range) {
                values.extend([low, high]);
            }
        }
    }
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.04 * (hi - lo) } else { 1.0 };
    (lo - pad, hi + pad)
}

#[allow(clippy::too_many_arguments)]
fn draw_panel(
    root: &Area<'_>,
    area: &Area<'_>,
    caption: &str,
    series: &[&Series],
    styles: &[MethodStyle],
    range: (f64, f64),
    episodes: usize,
    x_axis: bool,
    s: Scale,
) -> Result<()> {
    let (y_lo, y_hi) = y_range(series, range);
    // The x coordinate counts tenths of an episode, so that half an episode of room either side keeps
    // the first and last markers clear of the axes and the ticks stay on whole episodes.
    let last = i32::try_from(episodes.min(MAX_AXIS_EPISODES)).unwrap_or(i32::MAX / 16);
    let label_font = (FONT, s.font(13.0)).into_font().color(&TEXT);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, s.font(15.0)).into_font().color(&TEXT))
        .margin_left(s.px(8.0))
        .margin_right(s.px(12.0))
        .margin_top(s.px(4.0))
        .margin_bottom(s.px(6.0))
        .x_label_area_size(s.px(if x_axis { 48.0 } else { 26.0 }))
        .y_label_area_size(s.px(72.0))
        .build_cartesian_2d(5..10 * last + 5, y_lo..y_hi)?;
    let x_label = |tenths: &i32| {
        if tenths % 10 == 0 && (1..=last).contains(&(tenths / 10)) {
            (tenths / 10).to_string()
        } else {
            String::new()
        }
    };
    // Ticks beyond the possible returns (in the 4 % margin) are left unlabelled.
    let y_label = |v: &f64| {
        let slack = 1e-9 * (y_hi - y_lo);
        if *v < range.0 - slack || *v > range.1 + slack {
            String::new()
        } else {
            tick_label(*v)
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(episodes.min(10) + 2)
        .y_labels(6)
        .x_label_formatter(&x_label)
        .y_label_formatter(&y_label)
        .disable_x_mesh()
        .bold_line_style(BLACK.mix(0.10))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.mix(0.6))
        .label_style(label_font.clone())
        .axis_desc_style(label_font)
        .y_desc("return");
    if x_axis {
        mesh.x_desc("episode");
    }
    mesh.draw()?;
    let x = |e: usize| 10 * i32::try_from(e + 1).unwrap_or(last).min(last);
    // The bands first, all of them, so that no band covers a line: a light fill with thin edges, so
    // that overlapping bands stay apart instead of stacking into one dark blot.
    for (curve, style) in series.iter().zip(styles) {
        let band: Option<Vec<(f64, f64)>> = curve
            .low
            .iter()
            .zip(&curve.high)
            .map(|(&l, &h)| clip_band(l, h, range))
            .collect();
        let Some(band) = band.filter(|b| !b.is_empty()) else {
            continue;
        };
        let upper = band.iter().enumerate().map(|(e, b)| (x(e), b.1));
        let lower = band.iter().enumerate().rev().map(|(e, b)| (x(e), b.0));
        chart.draw_series(std::iter::once(Polygon::new(
            upper.clone().chain(lower.clone()).collect::<Vec<_>>(),
            style.colour.mix(0.07).filled(),
        )))?;
        for edge in [upper.collect::<Vec<_>>(), lower.collect()] {
            chart.draw_series(std::iter::once(PathElement::new(
                edge,
                style.colour.mix(0.45).stroke_width(s.width(0.8)),
            )))?;
        }
    }
    // The means in pixels, dashed in pixels; markers every `every` episodes, each method's phase
    // shifted by its index so that coinciding curves show every method's markers.
    let every = episodes.div_ceil(7).max(1);
    for (i, (curve, style)) in series.iter().zip(styles).enumerate() {
        let points: Vec<(f64, f64)> = curve
            .mean
            .iter()
            .enumerate()
            .filter(|(_, m)| m.is_finite())
            .map(|(e, &m)| {
                let (px, py) = chart.backend_coord(&(x(e), m));
                (f64::from(px), f64::from(py))
            })
            .collect();
        draw_line(root, &points, style, s)?;
        for (e, &m) in curve.mean.iter().enumerate() {
            if e % every == i % every && m.is_finite() {
                draw_marker(root, chart.backend_coord(&(x(e), m)), style, s)?;
            }
        }
    }
    Ok(())
}

/// The polyline through `points` (pixels) in a method's colour and dash pattern.
fn draw_line(root: &Area<'_>, points: &[(f64, f64)], style: &MethodStyle, s: Scale) -> Result<()> {
    for piece in style::dash_polyline(points, style.dash, s.0) {
        root.draw(&PathElement::new(
            piece
                .iter()
                .map(|&(px, py)| (px.round() as i32, py.round() as i32))
                .collect::<Vec<_>>(),
            style.colour.stroke_width(s.width(2.0)),
        ))?;
    }
    Ok(())
}

fn draw_marker(root: &Area<'_>, (x, y): (i32, i32), style: &MethodStyle, s: Scale) -> Result<()> {
    let r = f64::from(s.px(4.5).max(2));
    let at = |dx: f64, dy: f64| (x + (dx * r).round() as i32, y + (dy * r).round() as i32);
    let colour = style.colour;
    let line = colour.stroke_width(s.width(1.6));
    let hollow = |points: Vec<(i32, i32)>| -> Result<()> {
        root.draw(&Polygon::new(points.clone(), WHITE.filled()))?;
        let mut closed = points;
        closed.push(closed[0]);
        root.draw(&PathElement::new(closed, line))
    };
    match style.marker {
        Marker::Circle => root.draw(&Circle::new((x, y), r as i32, colour.filled())),
        Marker::Square => hollow(vec![
            at(-0.85, -0.85),
            at(0.85, -0.85),
            at(0.85, 0.85),
            at(-0.85, 0.85),
        ]),
        Marker::TriangleUp => root.draw(&Polygon::new(
            vec![at(0.0, -1.15), at(1.05, 0.8), at(-1.05, 0.8)],
            colour.filled(),
        )),
        Marker::Diamond => hollow(vec![
            at(0.0, -1.2),
            at(1.0, 0.0),
            at(0.0, 1.2),
            at(-1.0, 0.0),
        ]),
        Marker::Cross => {
            root.draw(&PathElement::new(vec![at(-0.9, -0.9), at(0.9, 0.9)], line))?;
            root.draw(&PathElement::new(vec![at(-0.9, 0.9), at(0.9, -0.9)], line))
        }
        Marker::TriangleDown => hollow(vec![at(0.0, 1.15), at(1.05, -0.8), at(-1.05, -0.8)]),
    }
}

/// The legend, in its own column right of the panels: one row per method (a line sample with its
/// dash pattern and marker, then the name), then what the bands are.
fn draw_legend(
    area: &Area<'_>,
    figure: &Figure<'_>,
    styles: &[MethodStyle],
    s: Scale,
) -> Result<()> {
    let font = TextStyle::from((FONT, s.font(14.0)).into_font())
        .color(&TEXT)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let small = TextStyle::from((FONT, s.font(12.0)).into_font())
        .color(&TEXT)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let (x0, x1) = (s.px(4.0), s.px(50.0));
    let row = s.px(26.0);
    let mut y = s.px(36.0);
    area.draw(&Text::new("method", (x0, y), font.clone()))?;
    for (curve, style) in figure.curves.iter().zip(styles) {
        y += row;
        let sample = vec![(f64::from(x0), f64::from(y)), (f64::from(x1), f64::from(y))];
        draw_line(area, &sample, style, s)?;
        draw_marker(area, ((x0 + x1) / 2, y), style, s)?;
        area.draw(&Text::new(
            curve.method.to_string(),
            (x1 + s.px(10.0), y),
            font.clone(),
        ))?;
    }
    y += row + s.px(8.0);
    if figure.runs > 1 {
        area.draw(&Rectangle::new(
            [(x0, y - s.px(7.0)), (x1, y + s.px(7.0))],
            BLACK.mix(0.08).filled(),
        ))?;
        area.draw(&Rectangle::new(
            [(x0, y - s.px(7.0)), (x1, y + s.px(7.0))],
            BLACK.mix(0.4).stroke_width(s.width(0.8)),
        ))?;
        area.draw(&Text::new(
            "95 % interval",
            (x1 + s.px(10.0), y),
            small.clone(),
        ))?;
        y += row;
        let (lo, hi) = figure.return_range;
        area.draw(&Text::new(
            format!("clipped to [{}, {}]", tick_label(lo), tick_label(hi)),
            (x0, y),
            small.clone(),
        ))?;
        y += row * 3 / 4;
        area.draw(&Text::new("(the possible returns)", (x0, y), small.clone()))?;
        y += row;
    }
    let runs = match figure.runs {
        1 => "n = 1 run".to_string(),
        n => format!("n = {n} runs"),
    };
    area.draw(&Text::new(runs, (x0, y), small))?;
    Ok(())
}

#[cfg(test)]
mod tests;

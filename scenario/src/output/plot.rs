//! Paper-style figures of a scenario's results, drawn with `plotters` to SVG
//! or PNG (by the file's extension): the mean average reward per patient with
//! ± std error bars per mechanism against the swept parameter, the compute
//! time per allocation step, and each method's paired difference from the
//! reference with its bootstrap interval. [`render`] writes every figure
//! of the crate (these, and `timeline`'s): the backend by the extension,
//! the shipped font, one error type.
//!
//! A swept Poisson arrival rate (`[arrivals] rate = [..]`) beside a swept
//! size draws one panel per rate, each against the size; a rate swept
//! alone is the x axis. Two swept sizes are refused, with or without a
//! rate.

use crate::config::method::Method;
use crate::config::Scenario;
use crate::output::report::{BoundRow, OptimumPercentage};
use crate::planners::uct::Budget;
use crate::sim::experiment::ResultRow;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: a figure must end in .svg or .png", .0.display())]
    Extension(PathBuf),
    #[error("{}: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("the scenario sweeps {0}: a figure has one swept parameter on its x axis (and a panel per [arrivals] rate)")]
    TooManySweeps(String),
}

/// The parameter on the x axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Axis {
    Patients,
    Resources,
    PathwayLength,
    /// The Poisson arrival rate, when it is the only parameter swept.
    Rate,
}

impl Axis {
    fn of(scenario: &Scenario) -> Result<Axis, PlotError> {
        let swept: Vec<(Axis, &str)> = [
            (Axis::Patients, scenario.patients.len(), "patients"),
            (Axis::Resources, scenario.resources.len(), "resources"),
            (
                Axis::PathwayLength,
                scenario.pathway_length.len(),
                "pathway_length",
            ),
        ]
        .into_iter()
        .filter(|(_, n, _)| *n > 1)
        .map(|(a, _, name)| (a, name))
        .collect();
        match swept.as_slice() {
            [] if scenario.ward.rates().len() > 1 => Ok(Axis::Rate),
            [] => Ok(Axis::Patients),
            [(a, _)] => Ok(*a),
            many => Err(PlotError::TooManySweeps(
                many.iter()
                    .map(|(_, n)| *n)
                    .collect::<Vec<_>>()
                    .join(" and "),
            )),
        }
    }

    fn value(self, row: &ResultRow) -> f64 {
        f64::from(match self {
            Axis::Patients => row.patients,
            Axis::Resources => row.resources,
            Axis::PathwayLength => row.pathway_length,
            Axis::Rate => return row.rate.unwrap_or(f64::NAN),
        })
    }

    fn label(self) -> &'static str {
        match self {
            Axis::Patients => "number of patients N",
            Axis::Resources => "number of resources M",
            Axis::PathwayLength => "resources needed per patient K",
            Axis::Rate => "Poisson arrival rate (patients per step)",
        }
    }

    /// Whether the axis counts (integer ticks) or measures (a rate).
    fn ticks(self) -> Ticks {
        match self {
            Axis::Rate => Ticks::Real,
            Axis::Patients | Axis::Resources | Axis::PathwayLength => Ticks::Integer,
        }
    }
}

/// The x axis's tick labels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ticks {
    /// Sizes: one tick per unit on a short axis, no decimals.
    Integer,
    /// Rates: as many decimals as a tick needs.
    Real,
}

fn register_font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        // DejaVu Sans (its licence is beside it); shipped so that PNGs render
        // the same on every machine, with no system fonts needed.
        let bytes: &'static [u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
        // The font is valid; a failure would only lose the text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// The figure's title: the scenario's name, its fixed sizes and UCT's budget.
fn title(scenario: &Scenario) -> String {
    let mut parts = vec![scenario.name.clone()];
    let mut sizes = Vec::new();
    if scenario.patients.len() == 1 {
        sizes.push(format!("N={}", scenario.patients[0]));
    }
    if scenario.resources.len() == 1 {
        sizes.push(format!("M={}", scenario.resources[0]));
    }
    sizes.push(format!("D={}", scenario.conditions));
    if scenario.pathway_length.len() == 1 {
        sizes.push(format!("K={}", scenario.pathway_length[0]));
    }
    sizes.push(format!("tau={}", scenario.horizon));
    parts.push(sizes.join(" "));
    parts.push(format!(
        "{} draws x {} trials",
        scenario.draws, scenario.trials
    ));
    if scenario.mechanisms.contains(&Method::Uct) {
        let budget = match scenario.uct.budget {
            Budget::Rollouts(n) => format!("UCT {n} rollouts/step"),
            Budget::Millis(ms) => format!("UCT {ms} ms/step"),
        };
        let trials = scenario
            .uct
            .trials
            .map(|t| format!(" x {t} trials"))
            .unwrap_or_default();
        parts.push(format!("{budget}{trials}"));
    }
    parts.join(" | ")
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// One series per method: `(x, y, bar's low end, bar's high end)` points in
/// increasing `x`.
type Series = Vec<(String, Vec<(f64, f64, f64, f64)>)>;

/// The methods' series, `y` giving a row's value and its bar's ends: one
/// per method, or per method and belief mode when the rows hold several
/// modes (named `method (mode)`).
fn series_with_bars(
    methods: &[Method],
    rows: &[ResultRow],
    axis: Axis,
    y: impl Fn(&ResultRow) -> (f64, f64, f64),
) -> Series {
    let modes = modes_of(rows);
    let mut out = Vec::new();
    for m in methods {
        for mode in &modes {
            let mut points: Vec<_> = rows
                .iter()
                .filter(|r| r.mechanism == m.name() && &r.beliefs == mode)
                .map(|r| {
                    let (v, low, high) = y(r);
                    (axis.value(r), v, low, high)
                })
                .collect();
            // Along the axis, whatever order the file lists its values in
            // (`rate = [2, 0.25]`): a line joins neighbours.
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            let name = if modes.len() > 1 {
                format!("{} ({mode})", m.name())
            } else {
                m.name().to_string()
            };
            out.push((name, points));
        }
    }
    out
}

/// Draws `scenario optimum`'s figure: per mechanism, its value as a
/// percentage of the optimum (mean value over draws / mean optimum) against
/// N, one panel per belief mode and Poisson rate.
pub fn plot_optimum_percent(
    scenario: &Scenario,
    rows: &[OptimumPercentage],
    path: &Path,
) -> Result<(), PlotError> {
    let mut groups: Vec<(Option<f64>, &str)> = Vec::new();
    for r in rows {
        if !groups.contains(&(r.rate, r.beliefs.as_str())) {
            groups.push((r.rate, &r.beliefs));
        }
    }
    // One panel per rate and belief mode, the mechanisms in the same
    // colours in each.
    let panels: Vec<(String, Series)> = groups
        .iter()
        .map(|&(rate, mode)| {
            let own = |r: &&OptimumPercentage| r.rate == rate && r.beliefs == mode;
            let mut names: Vec<&str> = Vec::new();
            for r in rows.iter().filter(own) {
                if !names.contains(&r.mechanism.as_str()) {
                    names.push(&r.mechanism);
                }
            }
            let data: Series = names
                .iter()
                .map(|&name| {
                    let points = rows
                        .iter()
                        .filter(own)
                        .filter(|r| r.mechanism == name)
                        .map(|r| (f64::from(r.patients), r.percent, r.percent, r.percent))
                        .collect();
                    (name.to_string(), points)
                })
                .collect();
            let rate = rate.map(|r| format!(" | rate = {r}")).unwrap_or_default();
            (format!("{}{rate} | beliefs = {mode}", scenario.name), data)
        })
        .collect();
    let label = "% of the exact optimum (mean value / mean optimum)";
    render_panels(
        path,
        &panels,
        ("patients N", Ticks::Integer),
        label,
        Scale::Linear,
        PANEL_WIDTH,
    )
}

/// `scenario bound --plot`: per rate and belief mode, each mechanism's mean
/// value over draws against `N`, and the mean Lagrangian bound as a line of
/// its own above them. `rows` come in chunks of the scenario's draws.
pub fn plot_bound(scenario: &Scenario, rows: &[BoundRow], path: &Path) -> Result<(), PlotError> {
    let draws = scenario.draws.max(1) as usize;
    // One panel per rate, belief mode and the point's other sizes (M, K),
    // which a scenario may sweep beside N.
    let key = |r: &BoundRow| (r.rate, r.beliefs.clone(), r.resources, r.pathway_length);
    let mut groups: Vec<(Option<f64>, String, u32, u32)> = Vec::new();
    for r in rows {
        if !groups.contains(&key(r)) {
            groups.push(key(r));
        }
    }
    let sizes_swept = groups
        .iter()
        .any(|g| (g.2, g.3) != (groups[0].2, groups[0].3));
    let mean = |chunk: &[BoundRow], f: &dyn Fn(&BoundRow) -> f64| {
        chunk.iter().map(f).sum::<f64>() / chunk.len() as f64
    };
    let panels: Vec<(String, Series)> = groups
        .iter()
        .map(|group| {
            let (rate, mode, m, k) = group.clone();
            let chunks: Vec<&[BoundRow]> = rows
                .chunks(draws)
                .filter(|c| key(&c[0]) == *group)
                .collect();
            let names: Vec<String> = chunks
                .first()
                .map(|c| c[0].values.keys().cloned().collect())
                .unwrap_or_default();
            let line = |f: &dyn Fn(&BoundRow) -> f64| -> Vec<(f64, f64, f64, f64)> {
                chunks
                    .iter()
                    .map(|c| {
                        let y = mean(c, f);
                        (f64::from(c[0].patients), y, y, y)
                    })
                    .collect()
            };
            let mut data: Series = vec![(
                "Lagrangian bound".to_string(),
                line(&|r: &BoundRow| r.bound.bound),
            )];
            for name in &names {
                data.push((
                    name.clone(),
                    line(&|r: &BoundRow| r.values[name].as_f64().unwrap_or(f64::NAN)),
                ));
            }
            let rate = rate.map(|r| format!(" | rate = {r}")).unwrap_or_default();
            let sizes = if sizes_swept {
                format!(" | M = {m}, K = {k}")
            } else {
                String::new()
            };
            (
                format!("{}{rate}{sizes} | beliefs = {mode}", scenario.name),
                data,
            )
        })
        .collect();
    render_panels(
        path,
        &panels,
        ("patients N", Ticks::Integer),
        "average reward per patient (mean over draws)",
        Scale::Linear,
        PANEL_WIDTH,
    )
}

/// The width of each panel of a figure of several; a figure of one chart
/// is [`CHART_WIDTH`] wide.
const PANEL_WIDTH: u32 = 560;
const CHART_WIDTH: u32 = 1000;

/// Draws one panel per `(title, series)`, side by side, each `width` wide
/// and with its own axes (a figure of one chart is one panel), to SVG or
/// PNG by the file's extension.
fn render_panels(
    path: &Path,
    panels: &[(String, Series)],
    (x_label, ticks): (&str, Ticks),
    y_label: &str,
    scale: Scale,
    width: u32,
) -> Result<(), PlotError> {
    let figure = Panels {
        panels,
        x_label,
        ticks,
        y_label,
        scale,
        width,
    };
    render(path, &figure)
}

/// A figure that any backend can draw: its size, and how to draw it on a
/// white root area. [`render`] picks the backend by the file's extension.
pub(crate) trait Figure {
    /// The figure's size in pixels, `(width, height)`.
    fn size(&self) -> (u32, u32);

    /// Draws the figure on `root`, already white; [`render`] presents it.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `figure` to `path`, SVG or PNG by its extension, with the shipped
/// font: every figure of the crate is written through here.
pub(crate) fn render(path: &Path, figure: &impl Figure) -> Result<(), PlotError> {
    fn on<DB: DrawingBackend>(
        root: DrawingArea<DB, Shift>,
        figure: &impl Figure,
    ) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        figure.draw(&root)?;
        root.present().map_err(|e| e.to_string())
    }
    register_font();
    let size = figure.size();
    let result = match path.extension().and_then(|e| e.to_str()) {
        Some("svg") => on(SVGBackend::new(path, size).into_drawing_area(), figure),
        Some("png") => on(BitMapBackend::new(path, size).into_drawing_area(), figure),
        _ => return Err(PlotError::Extension(path.to_path_buf())),
    };
    result.map_err(|message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    })
}

/// Line charts side by side, one per `(title, series)`.
struct Panels<'a> {
    panels: &'a [(String, Series)],
    x_label: &'a str,
    ticks: Ticks,
    y_label: &'a str,
    scale: Scale,
    width: u32,
}

impl Figure for Panels<'_> {
    fn size(&self) -> (u32, u32) {
        (self.width * self.panels.len().max(1) as u32, 650)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let areas = root.split_evenly((1, self.panels.len().max(1)));
        for (area, (title, data)) in areas.into_iter().zip(self.panels) {
            let x = (self.x_label, self.ticks);
            draw_lines(area, title, x, self.y_label, data, self.scale)?;
        }
        Ok(())
    }
}

/// The belief modes of `rows`, in order of appearance.
fn modes_of(rows: &[ResultRow]) -> Vec<String> {
    let mut modes: Vec<String> = Vec::new();
    for r in rows {
        if !modes.contains(&r.beliefs) {
            modes.push(r.beliefs.clone());
        }
    }
    modes
}

/// The methods' series, `y` giving a row's value and its symmetric error.
fn series(
    scenario: &Scenario,
    rows: &[ResultRow],
    axis: Axis,
    y: impl Fn(&ResultRow) -> (f64, f64),
) -> Series {
    series_with_bars(&scenario.mechanisms, rows, axis, |r| {
        let (v, e) = y(r);
        (v, v - e, v + e)
    })
}

/// The y axis of a figure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scale {
    /// Linear, with error bars.
    Linear,
    /// Logarithmic, points only.
    Log,
    /// Linear, with error bars, always showing 0 and a line there.
    Difference,
}

const REWARD_LABEL: &str = "average reward per patient (mean ± std over draws)";

/// Checks that the scenario can be drawn (one swept parameter at most).
pub fn check_axis(scenario: &Scenario) -> Result<(), PlotError> {
    Axis::of(scenario).map(|_| ())
}

/// The Poisson rates of `rows` that get a panel each: every rate, in
/// order of appearance, when there are several and the rate is not on the
/// x axis; none otherwise.
fn panel_rates(rows: &[ResultRow], axis: Axis) -> Vec<f64> {
    let mut rates: Vec<f64> = Vec::new();
    for r in rows {
        if let Some(rate) = r.rate {
            if !rates.contains(&rate) {
                rates.push(rate);
            }
        }
    }
    if axis == Axis::Rate || rates.len() < 2 {
        Vec::new()
    } else {
        rates
    }
}

/// One panel per rate of [`panel_rates`], each titled with its rate and
/// drawn by `data` from its own rows; `None` when there is one chart.
fn rate_panels(
    scenario: &Scenario,
    rows: &[ResultRow],
    axis: Axis,
    data: impl Fn(&[ResultRow]) -> Series,
) -> Option<Vec<(String, Series)>> {
    let rates = panel_rates(rows, axis);
    if rates.is_empty() {
        return None;
    }
    Some(
        rates
            .iter()
            .map(|&rate| {
                let own: Vec<ResultRow> = rows
                    .iter()
                    .filter(|r| r.rate == Some(rate))
                    .cloned()
                    .collect();
                (format!("{} | rate = {rate}", scenario.name), data(&own))
            })
            .collect(),
    )
}

/// Draws the mean average reward per patient, ± std over draws, per
/// mechanism, against the swept parameter: one panel per belief mode, or
/// per Poisson rate, when the scenario sweeps several (never both: a ward
/// with arrivals has the paper's beliefs only).
pub fn plot_rewards(scenario: &Scenario, rows: &[ResultRow], path: &Path) -> Result<(), PlotError> {
    let axis = Axis::of(scenario)?;
    let x = (axis.label(), axis.ticks());
    let modes = modes_of(rows);
    if let Some(panels) = rate_panels(scenario, rows, axis, |own| {
        series(scenario, own, axis, |r| (r.mean, r.std))
    }) {
        return render_panels(path, &panels, x, REWARD_LABEL, Scale::Linear, PANEL_WIDTH);
    }
    if modes.len() > 1 {
        // One panel per belief mode, each mechanism in the same colour.
        let panels: Vec<(String, Series)> = modes
            .iter()
            .map(|mode| {
                let own: Vec<ResultRow> = rows
                    .iter()
                    .filter(|r| &r.beliefs == mode)
                    .cloned()
                    .collect();
                let data = series(scenario, &own, axis, |r| (r.mean, r.std));
                (format!("{} | beliefs = {mode}", scenario.name), data)
            })
            .collect();
        return render_panels(path, &panels, x, REWARD_LABEL, Scale::Linear, PANEL_WIDTH);
    }
    let data = series(scenario, rows, axis, |r| (r.mean, r.std));
    render_panels(
        path,
        &[(title(scenario), data)],
        x,
        REWARD_LABEL,
        Scale::Linear,
        CHART_WIDTH,
    )
}

/// Draws each method's paired difference from the rows' reference
/// (`ResultRow::against`), with its 95% bootstrap interval, against the
/// swept parameter; the reference itself is the line at 0. One panel per
/// Poisson rate when the scenario sweeps several.
pub fn plot_paired(scenario: &Scenario, rows: &[ResultRow], path: &Path) -> Result<(), PlotError> {
    let axis = Axis::of(scenario)?;
    let against = rows.first().map(|r| r.against.clone()).unwrap_or_default();
    let methods: Vec<Method> = scenario
        .mechanisms
        .iter()
        .copied()
        .filter(|m| m.name() != against)
        .collect();
    let data = |own: &[ResultRow]| {
        series_with_bars(&methods, own, axis, |r| (r.diff, r.diff_low, r.diff_high))
    };
    let label =
        format!("paired difference from {against} (95% bootstrap interval over draws and trials)");
    let (panels, width) = match rate_panels(scenario, rows, axis, data) {
        Some(panels) => (panels, PANEL_WIDTH),
        None => (vec![(title(scenario), data(rows))], CHART_WIDTH),
    };
    render_panels(
        path,
        &panels,
        (axis.label(), axis.ticks()),
        &label,
        Scale::Difference,
        width,
    )
}

/// Draws the mean compute time per allocation step, per mechanism, against
/// the swept parameter, on a logarithmic axis; one panel per Poisson rate
/// when the scenario sweeps several.
pub fn plot_step_times(
    scenario: &Scenario,
    rows: &[ResultRow],
    path: &Path,
) -> Result<(), PlotError> {
    let axis = Axis::of(scenario)?;
    let data = |own: &[ResultRow]| series(scenario, own, axis, |r| (r.step_seconds * 1e6, 0.0));
    let (panels, width) = match rate_panels(scenario, rows, axis, data) {
        Some(panels) => (panels, PANEL_WIDTH),
        None => (vec![(title(scenario), data(rows))], CHART_WIDTH),
    };
    render_panels(
        path,
        &panels,
        (axis.label(), axis.ticks()),
        "microseconds per allocation step",
        Scale::Log,
        width,
    )
}

/// A tick label without floating-point noise: `0.25`, `3.5`, `1200`.
fn short_number(y: f64) -> String {
    let digits = if y >= 100.0 {
        0
    } else if y >= 1.0 {
        1
    } else {
        (-y.log10().floor()) as usize + 1
    };
    let text = format!("{y:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    (x_label, ticks): (&str, Ticks),
    y_label: &str,
    data: &Series,
    scale: Scale,
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<DB::ErrorType>| err.to_string();
    root.fill(&WHITE).map_err(e)?;
    let points = data.iter().flat_map(|(_, p)| p.iter());
    let (mut x_min, mut x_max, mut y_min, mut y_max) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, _, low, high) in points {
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_min = y_min.min(low);
        y_max = y_max.max(high);
    }
    if !x_min.is_finite() {
        return Err("no results to draw".to_string());
    }
    if scale == Scale::Difference {
        y_min = y_min.min(0.0);
        y_max = y_max.max(0.0);
    }
    let (x_pad, x_ticks) = match ticks {
        // About one tick per unit on a short axis (N = 2..4), so that no
        // two ticks print the same rounded number.
        Ticks::Integer => (
            ((x_max - x_min) * 0.05).max(0.5),
            ((x_max - x_min).round() as usize + 1).clamp(2, 10),
        ),
        // A rate's axis keeps its small values off zero.
        Ticks::Real => (((x_max - x_min) * 0.05).max(x_min.abs() * 0.05), 10),
    };
    let x_pad = if x_pad > 0.0 { x_pad } else { 0.5 };
    let x_format = move |x: &f64| match ticks {
        Ticks::Integer => format!("{x:.0}"),
        Ticks::Real => {
            let text = format!("{x:.3}");
            let text = text.trim_end_matches('0').trim_end_matches('.');
            if text == "-0" {
                "0".to_string()
            } else {
                text.to_string()
            }
        }
    };
    let (x_lo, x_hi) = (x_min - x_pad, x_max + x_pad);
    let title_style = ("sans-serif", 15).into_font();
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(title, title_style)
        .margin(18)
        .x_label_area_size(45)
        .y_label_area_size(70);
    // A small horizontal offset per series keeps error bars apart.
    let n_series = data.len() as f64;
    let offset = |i: usize| (i as f64 - (n_series - 1.0) / 2.0) * (x_max - x_min).max(1.0) * 0.006;
    if scale == Scale::Log {
        let lo = (y_min.max(1e-3)) / 1.5;
        let hi = y_max.max(lo * 10.0) * 1.5;
        let mut chart = builder
            .build_cartesian_2d(x_lo..x_hi, (lo..hi).log_scale())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(x_ticks)
            .x_label_formatter(&x_format)
            .y_label_formatter(&|y| short_number(*y))
            .light_line_style(RGBColor(235, 235, 235))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(e)?;
        for (i, (name, pts)) in data.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let pts: Vec<(f64, f64)> = pts.iter().map(|&(x, y, _, _)| (x, y.max(lo))).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(e)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(
                    pts.iter()
                        .map(|&(x, y)| Circle::new((x, y), 3, colour.filled())),
                )
                .map_err(e)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(e)?;
    } else {
        let pad = ((y_max - y_min) * 0.08).max(0.5);
        let mut chart = builder
            .build_cartesian_2d(x_lo..x_hi, (y_min - pad)..(y_max + pad))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(x_ticks)
            .x_label_formatter(&x_format)
            .light_line_style(RGBColor(235, 235, 235))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(e)?;
        if scale == Scale::Difference {
            chart
                .draw_series(LineSeries::new(
                    [(x_lo, 0.0), (x_hi, 0.0)],
                    BLACK.stroke_width(1),
                ))
                .map_err(e)?;
        }
        for (i, (name, pts)) in data.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let dx = offset(i);
            let shifted: Vec<(f64, f64, f64, f64)> = pts
                .iter()
                .map(|&(x, y, low, high)| (x + dx, y, low, high))
                .collect();
            chart
                .draw_series(LineSeries::new(
                    shifted.iter().map(|&(x, y, _, _)| (x, y)),
                    colour.stroke_width(2),
                ))
                .map_err(e)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(shifted.iter().map(|&(x, y, low, high)| {
                    ErrorBar::new_vertical(x, low, y, high, colour.stroke_width(1), 8)
                }))
                .map_err(e)?;
            chart
                .draw_series(
                    shifted
                        .iter()
                        .map(|&(x, y, _, _)| Circle::new((x, y), 3, colour.filled())),
                )
                .map_err(e)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::LowerLeft)
            .draw()
            .map_err(e)?;
    }
    // The caller presents the whole figure (one chart, or every panel).
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(patients: &str, resources: &str, rate: &str) -> Scenario {
        let text = format!(
            "name = \"p\"\npatients = {patients}\nresources = {resources}\nconditions = 2\npathway_length = 2\nhorizon = 8\ndraws = 2\ntrials = 2\nmechanisms = [\"regret-iterative\", \"fcfs\"]\nseed = 3\n\n[arrivals]\nrate = {rate}\n"
        );
        Scenario::parse(&text, Path::new("p.toml")).expect("valid")
    }

    /// One of `scenario run`'s figures.
    type Draw = fn(&Scenario, &[ResultRow], &Path) -> Result<(), PlotError>;

    /// An SVG of `figure` drawn from `scenario`'s rows, as text.
    fn svg(scenario: &Scenario, name: &str, figure: Draw) -> String {
        let rows = crate::sim::experiment::run(scenario, &|_| {}).expect("runs");
        let path =
            std::env::temp_dir().join(format!("aucmdp-plot-{}-{name}.svg", std::process::id()));
        figure(scenario, &rows, &path).expect("drawn");
        let text = std::fs::read_to_string(&path).expect("written");
        let _ = std::fs::remove_file(&path);
        text
    }

    /// A swept rate beside a swept size: a panel per rate in every figure;
    /// a rate swept alone: the x axis; two swept sizes: refused.
    #[test]
    fn a_swept_rate_draws_a_panel_per_rate_or_is_the_x_axis() {
        let both = scenario("[2, 3]", "2", "[0.25, 2]");
        assert_eq!(Axis::of(&both).expect("one size"), Axis::Patients);
        let figures: [(&str, Draw); 3] = [
            ("rewards", plot_rewards),
            ("paired", plot_paired),
            ("times", plot_step_times),
        ];
        for (name, figure) in figures {
            let text = svg(&both, name, figure);
            for title in ["p | rate = 0.25", "p | rate = 2"] {
                assert!(text.contains(title), "{name} lacks {title}");
            }
            assert!(
                text.contains(&format!("width=\"{}\"", 2 * PANEL_WIDTH)),
                "{name}: two panels"
            );
        }
        let alone = scenario("3", "2", "[0.25, 0.8, 2]");
        assert_eq!(Axis::of(&alone).expect("the rate"), Axis::Rate);
        let text = svg(&alone, "alone", plot_rewards);
        assert!(text.contains("Poisson arrival rate"), "the x axis");
        // Ticks with decimals, not sizes rounded to integers.
        for tick in ["0.4", "1.2"] {
            assert!(text.lines().any(|l| l.trim() == tick), "tick {tick}");
        }
        assert!(!text.contains("| rate ="), "one chart");
        // One rate: one chart, as before.
        let one = scenario("[2, 3]", "2", "0.8");
        assert!(!svg(&one, "one", plot_rewards).contains("| rate ="));
        let two = scenario("[2, 3]", "[2, 3]", "[0.25, 2]");
        let e = Axis::of(&two).expect_err("two sizes");
        assert!(e.to_string().contains("patients and resources"), "{e}");
    }

    /// A rate axis listed out of order (`rate = [2, 0.25, 0.8]`) is drawn
    /// in increasing rate: each series' points go along the axis.
    #[test]
    fn series_go_along_the_axis_whatever_the_files_order() {
        let s = scenario("3", "2", "[2, 0.25, 0.8]");
        let rows = crate::sim::experiment::run(&s, &|_| {}).expect("runs");
        let listed: Vec<f64> = rows.iter().filter_map(|r| r.rate).collect();
        assert_eq!(&listed[..3], &[2.0, 2.0, 0.25], "rows in file order");
        let series = series_with_bars(&s.mechanisms, &rows, Axis::Rate, |r| {
            (r.mean, r.mean, r.mean)
        });
        assert_eq!(series.len(), 2);
        for (name, points) in series {
            let x: Vec<f64> = points.iter().map(|p| p.0).collect();
            assert_eq!(x, [0.25, 0.8, 2.0], "{name}");
        }
    }
}

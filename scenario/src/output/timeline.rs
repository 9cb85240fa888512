//! The ward timeline: one trial drawn as a row per patient (patient 0 at
//! the top) against the run's steps. A row shows the patient's health at
//! each step it took part in as a coloured cell, each resource use as a bar
//! labelled with the resource's name, and markers at its arrival and its
//! discharge.
//!
//! Two halves: [`Timeline`] is plain data, built from a recorded
//! [`TrialOutcome`] by [`Timeline::of_trial`] (or by hand, for arrivals over
//! time and resources that last several steps), and [`draw_timeline`]
//! draws any `Timeline` to SVG or PNG through `plot`'s renderer (its
//! backend choice, shipped font and [`PlotError`]).

use crate::config::method::Method;
use crate::config::SweepPoint;
use crate::output::plot::{render, Figure, PlotError};
use crate::sim::simulate::TrialOutcome;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use protocol::Health;
use std::path::Path;

/// One trial as the timeline draws it.
#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    pub title: String,
    /// The x axis covers steps `0..steps`; anything later is not drawn.
    pub steps: u32,
    /// Each resource's name, by resource index: the label of its uses (a
    /// resource without a name here is labelled `r<index>`).
    pub resource_names: Vec<String>,
    /// One row per patient, drawn top to bottom in this order.
    pub rows: Vec<TimelineRow>,
}

/// One patient's row.
#[derive(Clone, Debug, PartialEq)]
pub struct TimelineRow {
    pub patient: u32,
    /// The first step the patient takes part in (its arrival marker).
    pub arrival: u32,
    /// One past the last step it took part in: its discharge step + 1, or
    /// the end of the run.
    pub end: u32,
    /// `(step, health at the start of that step)` for each step of
    /// `arrival..end`, in step order: the row's cells, and nothing outside
    /// them is coloured.
    pub health: Vec<(u32, Health)>,
    pub uses: Vec<Use>,
    /// The step whose move discharged the patient (its last, `end - 1`);
    /// `None` if it was still in the ward when the run ended.
    pub discharged_at: Option<u32>,
}

/// A resource held by a patient over steps `start..end` (end exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Use {
    pub resource: u32,
    pub start: u32,
    pub end: u32,
}

impl Timeline {
    /// The timeline of a recorded trial (`Simulator::run` with `record`, or
    /// `scenario launch`'s outcome). A patient arrives at `arrivals[p]`
    /// (0 where missing) in health Sick; each step of its trace from then
    /// on is a cell with its health at the start of the step, until the
    /// step that discharged it or a gap in the trace. A grant at step `t`
    /// of resource `r` is a use of `t..t + durations[r]` (1 where missing).
    pub fn of_trial(
        point: &SweepPoint,
        method: Method,
        draw: u32,
        trial: u32,
        outcome: &TrialOutcome,
        durations: &[u32],
        arrivals: &[u32],
    ) -> Timeline {
        let n = point.point.patients;
        let duration = |r: u32| durations.get(r as usize).copied().unwrap_or(1).max(1);
        let rows: Vec<TimelineRow> = (0..n)
            .map(|patient| {
                let arrival = arrivals.get(patient as usize).copied().unwrap_or(0);
                let mut health = Vec::new();
                let mut current = Health::Sick;
                let mut discharged_at = None;
                let steps = outcome
                    .trace
                    .iter()
                    .filter(|s| s.patient == patient && s.step >= arrival);
                for s in steps {
                    // A step missing from the trace (a lost report) ends
                    // what is known of the patient.
                    let expected = health.last().map_or(arrival, |&(t, _)| t + 1);
                    if s.step != expected {
                        break;
                    }
                    health.push((s.step, current));
                    current = s.outcome.health;
                    if s.outcome.discharged {
                        discharged_at = Some(s.step);
                        break;
                    }
                }
                let end = health.last().map_or(arrival, |&(t, _)| t + 1);
                let uses = outcome
                    .allocations
                    .iter()
                    .filter(|(_, g)| g.patient == patient)
                    .map(|&(t, g)| Use {
                        resource: g.resource,
                        start: t,
                        end: t + duration(g.resource),
                    })
                    .collect();
                TimelineRow {
                    patient,
                    arrival,
                    end,
                    health,
                    uses,
                    discharged_at,
                }
            })
            .collect();
        let steps = rows
            .iter()
            .flat_map(|r| std::iter::once(r.end).chain(r.uses.iter().map(|u| u.end)))
            .max()
            .unwrap_or(0)
            .max(1);
        Timeline {
            title: format!(
                "{method}: N = {n}, draw {draw}, trial {trial}: average reward per patient {:.3}",
                outcome.average_reward()
            ),
            steps,
            resource_names: (0..point.point.resources)
                .map(|r| format!("r{r}"))
                .collect(),
            rows,
        }
    }

    /// The label of `resource`'s uses.
    fn resource_name(&self, resource: u32) -> String {
        self.resource_names
            .get(resource as usize)
            .cloned()
            .unwrap_or_else(|| format!("r{resource}"))
    }
}

/// Draws `timeline` to `path`, SVG or PNG by its extension.
pub fn draw_timeline(timeline: &Timeline, path: &Path) -> Result<(), PlotError> {
    render(path, &Drawing::new(timeline))
}

/// Okabe and Ito's colour-blind-safe palette: bluish green, yellow and
/// vermillion differ in hue for every common colour vision deficiency, and
/// yellow in lightness too.
fn health_colour(h: Health) -> RGBColor {
    match h {
        Health::Healthy => RGBColor(0, 158, 115),
        Health::Sick => RGBColor(240, 228, 66),
        Health::Critical => RGBColor(213, 94, 0),
    }
}

fn health_label(h: Health) -> &'static str {
    match h {
        Health::Healthy => "Healthy",
        Health::Sick => "Sick",
        Health::Critical => "Critical",
    }
}

/// A use's bar: a neutral dark grey, apart from every health colour, with
/// its label in white.
const BAR: RGBColor = RGBColor(80, 80, 80);
const GRID: RGBColor = RGBColor(225, 225, 225);
const STRIPE: RGBColor = RGBColor(246, 246, 246);

/// Pixels: room for the row labels on the left, the title and the legend
/// above, the step axis below.
const LEFT: u32 = 96;
const RIGHT: u32 = 24;
const TOP: u32 = 84;
const BOTTOM: u32 = 56;
/// A row's height: as tall as this while the rows fit in
/// [`ROWS_HEIGHT`], thinner (down to [`MIN_ROW`]) for a larger ward, so
/// that the figure grows with N and stays a figure.
const MAX_ROW: u32 = 26;
const MIN_ROW: u32 = 3;
const ROWS_HEIGHT: u32 = 2600;
/// Row labels at least this far apart: on thin rows, every k-th row only.
const LABEL_GAP: u32 = 14;
/// Bar labels only on rows at least this tall.
const LABELLED_ROW: u32 = 16;
/// The plot's width: 28 pixels a step, within these bounds.
const STEP_WIDTH: u32 = 28;
const MIN_PLOT_WIDTH: u32 = 900;
const MAX_PLOT_WIDTH: u32 = 2400;

/// A timeline with its pixel geometry.
struct Drawing<'a> {
    timeline: &'a Timeline,
    row_height: u32,
    cell_width: f64,
    plot_width: u32,
    /// Every `label_every`-th row is labelled.
    label_every: usize,
}

impl<'a> Drawing<'a> {
    fn new(timeline: &'a Timeline) -> Drawing<'a> {
        let n = timeline.rows.len().max(1) as u32;
        let row_height = (ROWS_HEIGHT / n).clamp(MIN_ROW, MAX_ROW);
        let steps = timeline.steps.max(1);
        let plot_width = steps
            .saturating_mul(STEP_WIDTH)
            .clamp(MIN_PLOT_WIDTH, MAX_PLOT_WIDTH);
        Drawing {
            timeline,
            row_height,
            cell_width: f64::from(plot_width) / f64::from(steps),
            plot_width,
            label_every: LABEL_GAP.div_ceil(row_height) as usize,
        }
    }

    fn rows_height(&self) -> u32 {
        self.row_height * self.timeline.rows.len() as u32
    }

    /// The left edge of step `t`.
    fn x(&self, t: u32) -> i32 {
        LEFT as i32 + (f64::from(t) * self.cell_width).round() as i32
    }

    /// The top of row `i`.
    fn y(&self, i: usize) -> i32 {
        (TOP + self.row_height * i as u32) as i32
    }

    /// The tick spacing of the step axis: the first of 1, 2, 5, 10, 20,
    /// ... that leaves 32 pixels between ticks.
    fn tick_every(&self) -> u32 {
        (0u32..)
            .map(|k| [1u32, 2, 5][(k % 3) as usize].saturating_mul(10u32.saturating_pow(k / 3)))
            .find(|&every| {
                f64::from(every) * self.cell_width >= 32.0 || every >= self.timeline.steps
            })
            .unwrap_or(1)
    }
}

fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", size).into_font())
}

impl Figure for Drawing<'_> {
    fn size(&self) -> (u32, u32) {
        (
            LEFT + self.plot_width + RIGHT,
            TOP + self.rows_height() + BOTTOM,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |err: DrawingAreaErrorKind<DB::ErrorType>| err.to_string();
        let t = self.timeline;
        let (width, _) = self.size();
        root.draw(&Text::new(
            t.title.as_str(),
            (width as i32 / 2, 12),
            font(17).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(e)?;
        self.draw_legend(root)?;
        // Zebra stripes and step lines behind the rows, to follow a row
        // and a step across a large ward.
        let (left, right) = (self.x(0), self.x(t.steps));
        let bottom = self.y(t.rows.len());
        for i in (1..t.rows.len()).step_by(2) {
            root.draw(&Rectangle::new(
                [(left, self.y(i)), (right, self.y(i + 1))],
                STRIPE.filled(),
            ))
            .map_err(e)?;
        }
        let every = self.tick_every();
        for step in (0..=t.steps).step_by(every as usize) {
            root.draw(&PathElement::new(
                vec![(self.x(step), TOP as i32), (self.x(step), bottom)],
                GRID.stroke_width(1),
            ))
            .map_err(e)?;
        }
        for (i, row) in t.rows.iter().enumerate() {
            self.draw_row(root, i, row)?;
        }
        // The step axis: a tick and its number under the cell of each
        // `every`-th step.
        root.draw(&PathElement::new(
            vec![(left, bottom), (right, bottom)],
            BLACK.stroke_width(1),
        ))
        .map_err(e)?;
        for step in (0..t.steps).step_by(every as usize) {
            let centre = (self.x(step) + self.x(step + 1)) / 2;
            root.draw(&PathElement::new(
                vec![(centre, bottom), (centre, bottom + 5)],
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
            root.draw(&Text::new(
                step.to_string(),
                (centre, bottom + 8),
                font(12).pos(Pos::new(HPos::Center, VPos::Top)),
            ))
            .map_err(e)?;
        }
        root.draw(&Text::new(
            "step",
            ((left + right) / 2, bottom + 30),
            font(14).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(e)?;
        Ok(())
    }
}

impl Drawing<'_> {
    /// Row `i`: its label, its health cells in the upper strip, its uses as
    /// bars in the lower one, and its markers across both.
    fn draw_row<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        i: usize,
        row: &TimelineRow,
    ) -> Result<(), String> {
        let e = |err: DrawingAreaErrorKind<DB::ErrorType>| err.to_string();
        let steps = self.timeline.steps;
        let top = self.y(i);
        let h = self.row_height as i32;
        let centre = top + h / 2;
        if i.is_multiple_of(self.label_every) {
            root.draw(&Text::new(
                format!("patient {}", row.patient),
                (LEFT as i32 - 8, centre),
                font(12).pos(Pos::new(HPos::Right, VPos::Center)),
            ))
            .map_err(e)?;
        }
        // Upper strip: health; lower strip: uses. A pixel apart where there
        // is room.
        let gap = i32::from(h >= 8);
        let split = top + (h * 9) / 20;
        let cell_gap = i32::from(self.cell_width >= 4.0);
        for &(step, health) in &row.health {
            if step >= steps {
                continue;
            }
            root.draw(&Rectangle::new(
                [
                    (self.x(step), top + gap),
                    (self.x(step + 1) - cell_gap, split),
                ],
                health_colour(health).filled(),
            ))
            .map_err(e)?;
        }
        let label_style = font(11)
            .color(&WHITE)
            .pos(Pos::new(HPos::Center, VPos::Center));
        for u in &row.uses {
            let (start, end) = (u.start.min(steps), u.end.min(steps));
            if start >= end {
                continue;
            }
            let (x0, x1) = (self.x(start) + cell_gap, self.x(end) - cell_gap);
            let (y0, y1) = (split + gap, top + h - gap);
            root.draw(&Rectangle::new([(x0, y0), (x1, y1)], BAR.filled()))
                .map_err(e)?;
            let name = self.timeline.resource_name(u.resource);
            if self.row_height >= LABELLED_ROW {
                let (w, _) = root.estimate_text_size(&name, &label_style).map_err(e)?;
                if (w as i32) + 2 <= x1 - x0 {
                    root.draw(&Text::new(
                        name,
                        ((x0 + x1) / 2, (y0 + y1) / 2),
                        label_style.clone(),
                    ))
                    .map_err(e)?;
                }
            }
        }
        let size = (h / 2 - 1).clamp(2, 8);
        if row.arrival < steps {
            root.draw(&arrival_marker(self.x(row.arrival), centre, size))
                .map_err(e)?;
        }
        if let Some(d) = row.discharged_at.filter(|&d| d < steps) {
            root.draw(&discharge_marker(self.x(d + 1), centre, size))
                .map_err(e)?;
        }
        Ok(())
    }

    /// One line under the title: the three health colours, a use's bar,
    /// and the two markers.
    fn draw_legend<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |err: DrawingAreaErrorKind<DB::ErrorType>| err.to_string();
        let style = font(13).pos(Pos::new(HPos::Left, VPos::Center));
        let y = 54;
        let mut x = LEFT as i32;
        let label = |x: &mut i32, text: &str| -> Result<(), String> {
            root.draw(&Text::new(text.to_string(), (*x, y), style.clone()))
                .map_err(e)?;
            let (w, _) = root.estimate_text_size(text, &style).map_err(e)?;
            *x += w as i32 + 22;
            Ok(())
        };
        for h in Health::ALL {
            root.draw(&Rectangle::new(
                [(x, y - 6), (x + 22, y + 6)],
                health_colour(h).filled(),
            ))
            .map_err(e)?;
            x += 28;
            label(&mut x, health_label(h))?;
        }
        root.draw(&Rectangle::new([(x, y - 6), (x + 22, y + 6)], BAR.filled()))
            .map_err(e)?;
        x += 28;
        label(&mut x, "resource use (labelled with the resource)")?;
        root.draw(&arrival_marker(x, y, 7)).map_err(e)?;
        x += 18;
        label(&mut x, "arrival")?;
        root.draw(&discharge_marker(x + 7, y, 7)).map_err(e)?;
        x += 18;
        label(&mut x, "discharge (end of its step)")?;
        Ok(())
    }
}

/// A triangle pointing right, its left edge at `x`.
fn arrival_marker(x: i32, y: i32, size: i32) -> Polygon<(i32, i32)> {
    Polygon::new(
        vec![(x, y - size), (x + size + size / 2, y), (x, y + size)],
        BLACK.filled(),
    )
}

/// A diamond centred on `x`.
fn discharge_marker(x: i32, y: i32, size: i32) -> Polygon<(i32, i32)> {
    Polygon::new(
        vec![(x, y - size), (x + size, y), (x, y + size), (x - size, y)],
        BLACK.filled(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::simulate::PatientStep;
    use agent::StepOutcome;
    use auctioneer::Mechanism;
    use protocol::Grant;

    fn point(patients: u32) -> SweepPoint {
        SweepPoint::new(patients, 4, 4, 4, 10)
    }

    fn step(step: u32, patient: u32, health: Health, discharged: bool) -> PatientStep {
        PatientStep {
            step,
            patient,
            granted: false,
            outcome: StepOutcome {
                reward: 1.0,
                health,
                discharged,
            },
        }
    }

    fn grant(step: u32, patient: u32, resource: u32) -> (u32, Grant) {
        (step, Grant { patient, resource })
    }

    /// Patient 0 moves Sick -> Critical -> Healthy and is discharged by
    /// its step 2; patient 1 stays in to the end of a 6-step run.
    fn outcome() -> TrialOutcome {
        use Health::*;
        let mut trace = vec![
            step(0, 0, Critical, false),
            step(1, 0, Healthy, false),
            step(2, 0, Healthy, true),
        ];
        trace.extend((0..6).map(|t| step(t, 1, Sick, false)));
        trace.sort_by_key(|s| (s.step, s.patient));
        TrialOutcome {
            rewards: vec![3.0, 6.0],
            allocations: vec![grant(1, 0, 2), grant(3, 1, 0)],
            trace,
        }
    }

    fn of(outcome: &TrialOutcome, durations: &[u32], arrivals: &[u32]) -> Timeline {
        let method = Method::Auction(Mechanism::Fcfs);
        Timeline::of_trial(&point(2), method, 1, 3, outcome, durations, arrivals)
    }

    #[test]
    fn a_patient_discharged_mid_run_has_no_cells_after_its_discharge() {
        let t = of(&outcome(), &[1; 4], &[0; 2]);
        use Health::*;
        let discharged = &t.rows[0];
        assert_eq!(discharged.discharged_at, Some(2));
        assert_eq!(discharged.end, 3);
        // The health at the start of each step: Sick on arrival, then what
        // each step moved it to; the Healthy it left in has no cell.
        assert_eq!(
            discharged.health,
            vec![(0, Sick), (1, Critical), (2, Healthy)]
        );
        let stayed = &t.rows[1];
        assert_eq!(stayed.discharged_at, None);
        assert_eq!(stayed.end, 6);
        assert_eq!(
            stayed.health.iter().map(|c| c.0).collect::<Vec<_>>(),
            (0..6).collect::<Vec<_>>()
        );
        assert_eq!(t.steps, 6);
        assert_eq!(t.resource_names, ["r0", "r1", "r2", "r3"]);
    }

    #[test]
    fn a_grant_is_a_use_of_its_resources_duration() {
        let t = of(&outcome(), &[1; 4], &[0; 2]);
        let one = |resource, start, end| Use {
            resource,
            start,
            end,
        };
        assert_eq!(t.rows[0].uses, vec![one(2, 1, 2)]);
        assert_eq!(t.rows[1].uses, vec![one(0, 3, 4)]);
        let long = of(&outcome(), &[3, 1, 1, 1], &[0; 2]);
        assert_eq!(long.rows[1].uses, vec![one(0, 3, 6)]);
        assert_eq!(long.rows[0].uses, vec![one(2, 1, 2)]);
        // A use that outlasts the trace widens the axis to show it.
        let longer = of(&outcome(), &[5, 1, 1, 1], &[0; 2]);
        assert_eq!(longer.rows[1].uses, vec![one(0, 3, 8)]);
        assert_eq!(longer.steps, 8);
    }

    #[test]
    fn a_late_arrival_has_no_cells_before_it() {
        use Health::*;
        let mut late = outcome();
        // Patient 1 arrives at step 2: its trace starts there, and its
        // step 3 makes it critical.
        late.trace.retain(|s| s.patient != 1 || s.step >= 2);
        for s in &mut late.trace {
            if s.patient == 1 && s.step == 3 {
                s.outcome.health = Critical;
            }
        }
        let t = of(&late, &[1; 4], &[0, 2]);
        let row = &t.rows[1];
        assert_eq!(row.arrival, 2);
        assert_eq!(row.health[0], (2, Sick));
        assert_eq!(row.health[2], (4, Critical));
        assert!(row.health.iter().all(|&(s, _)| (2..row.end).contains(&s)));
        assert_eq!(row.end, 6);
        // A trace that (wrongly) holds steps before the arrival does not
        // colour them either.
        let t = of(&outcome(), &[1; 4], &[0, 2]);
        assert_eq!(t.rows[1].health.first(), Some(&(2, Sick)));
    }

    #[test]
    fn a_gap_in_the_trace_ends_what_is_known() {
        let mut gap = outcome();
        gap.trace.retain(|s| s.patient != 1 || s.step != 3);
        let t = of(&gap, &[1; 4], &[0; 2]);
        assert_eq!(t.rows[1].end, 3);
        assert_eq!(t.rows[1].discharged_at, None);
    }

    #[test]
    fn the_title_names_the_trial_and_its_average_reward() {
        let t = of(&outcome(), &[1; 4], &[0; 2]);
        assert_eq!(
            t.title,
            "fcfs: N = 2, draw 1, trial 3: average reward per patient 4.500"
        );
    }

    fn svg(timeline: &Timeline) -> (String, tempfile::TempDir) {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("t.svg");
        draw_timeline(timeline, &path).expect("drawn");
        (std::fs::read_to_string(&path).expect("svg"), dir)
    }

    /// A ward of `n` patients, each with one use of resource `p % 4`.
    fn ward(n: u32) -> Timeline {
        let trace = (0..n)
            .flat_map(|p| (0..=p % 7).map(move |t| step(t, p, Health::Sick, t == p % 7)))
            .collect();
        let outcome = TrialOutcome {
            rewards: vec![0.0; n as usize],
            allocations: (0..n).map(|p| grant(p % 7, p, p % 4)).collect(),
            trace,
        };
        let method = Method::Auction(Mechanism::RegretIterative);
        Timeline::of_trial(&point(n), method, 0, 0, &outcome, &[1; 4], &[])
    }

    /// How many text elements of the SVG read exactly `label`.
    fn count(text: &str, label: &str) -> usize {
        text.matches(&format!(">\n{label}\n</text>")).count()
    }

    #[test]
    fn every_row_and_every_use_is_labelled_at_fifty_patients() {
        let t = ward(50);
        let (text, _dir) = svg(&t);
        for p in 0..50 {
            assert_eq!(count(&text, &format!("patient {p}")), 1, "patient {p}");
        }
        for r in 0..4 {
            let uses = (0..50).filter(|p| p % 4 == r).count();
            assert_eq!(count(&text, &format!("r{r}")), uses, "r{r}");
        }
        for word in ["Healthy", "Sick", "Critical", "arrival", "discharge"] {
            assert!(text.contains(word), "{word}");
        }
        assert!(text.contains(&t.title));
        // The rows set the height: 50 rows of the full height.
        let drawing = Drawing::new(&t);
        assert_eq!(drawing.row_height, MAX_ROW);
        assert_eq!(drawing.size().1, TOP + 50 * MAX_ROW + BOTTOM);
    }

    #[test]
    fn a_large_ward_has_thinner_rows_and_fewer_labels() {
        let t = ward(400);
        let drawing = Drawing::new(&t);
        assert!(drawing.row_height < MAX_ROW);
        assert!(drawing.size().1 <= TOP + ROWS_HEIGHT + BOTTOM);
        let (text, _dir) = svg(&t);
        let labels = text.matches(">\npatient ").count();
        assert!(
            labels < 400 && labels * drawing.label_every >= 400,
            "{labels}"
        );
        assert_eq!(count(&text, "patient 0"), 1);
        // Rows too thin for a legible bar label carry none.
        assert_eq!(count(&text, "r0"), 0);
    }

    #[test]
    fn step_ticks_are_legible_on_a_long_run() {
        let mut t = ward(3);
        t.steps = 400;
        let drawing = Drawing::new(&t);
        let every = drawing.tick_every();
        assert!(f64::from(every) * drawing.cell_width >= 32.0, "{every}");
        assert_eq!(Drawing::new(&ward(3)).tick_every(), 1);
    }

    #[test]
    fn a_figure_must_be_svg_or_png() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("t.txt");
        let e = draw_timeline(&ward(2), &path).expect_err("refused");
        assert!(matches!(e, PlotError::Extension(_)), "{e}");
        assert!(!path.exists());
        let png = dir.path().join("t.png");
        draw_timeline(&ward(2), &png).expect("drawn");
        let bytes = std::fs::read(&png).expect("png");
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
    }
}

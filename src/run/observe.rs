//! What watches a run: the [`Observer`] trait (every method a no-op by default) and the
//! observers every front end shares that need nothing but the records: [`Reports`] (every
//! report kept, for `--reports` and comparisons) and [`FrameProgress`] (a progress bar).

use std::sync::Arc;

use super::{RunReport, StepRecord};
use crate::dataset::Frame;

/// An observer's failure (a file that cannot be written); it stops the run.
pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Watches a run's frame loop ([`super::Run::run_to`]).
pub trait Observer<R: RunReport> {
    /// Frame `frame` was read and prepared (detector applied); the trackers step next.
    fn frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
        let _ = frame;
        Ok(())
    }

    /// Tracker `tracker` stepped `frame`.
    fn step(
        &mut self,
        tracker: usize,
        frame: &Frame,
        record: &Arc<StepRecord<R>>,
    ) -> Result<(), ObserverError> {
        let _ = (tracker, frame, record);
        Ok(())
    }

    /// Tracker `tracker` failed at `frame` and stops there.
    fn failed(&mut self, tracker: usize, frame: usize, error: &str) {
        let _ = (tracker, frame, error);
    }
}

/// Every report of every tracker, in frame order (a tracker stepped again after a rewind
/// has its later frames replaced).
#[derive(Debug, Clone)]
pub struct Reports<R: RunReport> {
    reports: Vec<Vec<R>>,
}

impl<R: RunReport> Reports<R> {
    /// Empty, for `trackers` trackers.
    pub fn new(trackers: usize) -> Self {
        Self {
            reports: vec![Vec::new(); trackers],
        }
    }

    /// Per tracker, its reports.
    pub fn reports(&self) -> &[Vec<R>] {
        &self.reports
    }

    /// Per tracker, its reports, taken.
    pub fn into_reports(self) -> Vec<Vec<R>> {
        self.reports
    }
}

impl<R: RunReport> Observer<R> for Reports<R> {
    fn step(
        &mut self,
        tracker: usize,
        _frame: &Frame,
        record: &Arc<StepRecord<R>>,
    ) -> Result<(), ObserverError> {
        if self.reports.len() <= tracker {
            self.reports.resize(tracker + 1, Vec::new());
        }
        let kept = &mut self.reports[tracker];
        kept.truncate(record.report.frame());
        kept.push(record.report.clone());
        Ok(())
    }
}

/// A progress bar of frames (indicatif) on standard error; hidden when it is not a
/// terminal.
#[derive(Debug)]
pub struct FrameProgress {
    bar: indicatif::ProgressBar,
}

impl FrameProgress {
    /// A bar of `frames` frames, drawn on standard error when it is a terminal and
    /// `visible`.
    pub fn new(frames: usize, visible: bool) -> Self {
        let bar = if visible {
            indicatif::ProgressBar::new(frames as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        Self::styled(bar, "frames")
    }

    /// A bar in `multi` (one of several, as `eval` shows one per running job), labelled
    /// `label`.
    pub fn in_multi(multi: &indicatif::MultiProgress, frames: usize, label: &str) -> Self {
        let bar = multi.add(indicatif::ProgressBar::new(frames as u64));
        bar.set_message(label.to_string());
        Self::styled(bar, "frames")
    }

    fn styled(bar: indicatif::ProgressBar, unit: &str) -> Self {
        if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
            "{{msg}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}}"
        )) {
            bar.set_style(style.progress_chars("#>-"));
        }
        Self { bar }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl<R: RunReport> Observer<R> for FrameProgress {
    fn frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
        self.bar.set_position(frame.index as u64 + 1);
        Ok(())
    }
}

impl Drop for FrameProgress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

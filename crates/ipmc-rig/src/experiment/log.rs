//! What a run reports as it goes: a row per update, progress, and where they go.

use crate::Result;
use crate::faults::FaultKind;
/// One line of the log: per frame (camera feedback) or per telemetry sample (laser).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time since the run's start (s): the frame's or the sample's arrival.
    pub t_s: f64,
    /// The camera frame's index, `None` with laser feedback.
    pub frame: Option<usize>,
    /// From the reading's arrival to the command written (ms).
    pub capture_to_command_ms: f64,
    /// The measured tip (camera) or laser spot (mm from its zero); the last one when lost.
    pub tip_mm: f64,
    /// The reference (mm); NaN open loop.
    pub r_mm: f64,
    /// `r − tip` (mm); NaN open loop.
    pub e_mm: f64,
    /// The command sent (V, after the host's clamp).
    pub u_cmd_v: f64,
    /// The voltage the drive reported applied in its latest telemetry (V).
    pub u_applied_v: f64,
    /// The latest current (mA).
    pub current_ma: f64,
    /// The tracker's status (`ok`, `predicted`, `lost`; `laser` with laser feedback).
    pub status: &'static str,
    /// The fault that stopped the run, on the last row.
    pub fault: Option<FaultKind>,
}

/// Progress for a live display, every ~0.25 s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Phase: `learn`, `rest`, `run`.
    pub phase: &'static str,
    /// Time in the phase (s).
    pub t_s: f64,
    /// The latest row (in the run).
    pub row: Option<Row>,
    /// Frames lost so far.
    pub lost_frames: u64,
    /// The latency's p99 so far (ms).
    pub latency_p99_ms: f64,
}

/// Where rows and progress go.
pub trait Recorder {
    /// One row of the run.
    ///
    /// # Errors
    /// The log cannot be written (the run stops at 0 V).
    fn row(&mut self, row: &Row) -> Result<()>;

    /// A progress report (default: none).
    fn progress(&mut self, _p: &Progress) {}
}

impl Recorder for Vec<Row> {
    fn row(&mut self, row: &Row) -> Result<()> {
        self.push(*row);
        Ok(())
    }
}

//! What a run measured, and the histograms its latency and jitter figures come from.

use crate::faults::Fault;
use ipmc_control::metrics::HoldTime;
/// Latency and jitter figures (ms). Serialized as `p50`, `p99`, `max`, `count` (under a key
/// that names the unit, as in `ipmc run --json`'s `latency_ms`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Percentiles {
    /// Median.
    #[cfg_attr(feature = "serde", serde(rename = "p50"))]
    pub p50_ms: f64,
    /// 99th percentile.
    #[cfg_attr(feature = "serde", serde(rename = "p99"))]
    pub p99_ms: f64,
    /// Largest.
    #[cfg_attr(feature = "serde", serde(rename = "max"))]
    pub max_ms: f64,
    /// Samples.
    pub count: u64,
}

/// A fixed histogram, 10 µs bins up to 1 s, so recording allocates nothing.
pub(super) struct Histogram {
    bins: Vec<u32>,
    max_ms: f64,
    count: u64,
}

impl Histogram {
    const BIN_MS: f64 = 0.01;

    pub(super) fn new() -> Self {
        Self {
            bins: vec![0; 100_001],
            max_ms: 0.0,
            count: 0,
        }
    }

    pub(super) fn record(&mut self, ms: f64) {
        let ms = ms.max(0.0);
        let i = ((ms / Self::BIN_MS) as usize).min(self.bins.len() - 1);
        self.bins[i] += 1;
        self.max_ms = self.max_ms.max(ms);
        self.count += 1;
    }

    pub(super) fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let want = (q * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= want {
                return ((i + 1) as f64 * Self::BIN_MS).min(self.max_ms);
            }
        }
        self.max_ms
    }

    pub(super) fn summary(&self) -> Percentiles {
        Percentiles {
            p50_ms: self.quantile(0.5),
            p99_ms: self.quantile(0.99),
            max_ms: self.max_ms,
            count: self.count,
        }
    }
}

/// Why the run ended. Serialized as `{"reason": "completed"}` or `{"reason": "fault", "fault":
/// …, "t_s": …, "detail": …}`.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(tag = "reason", rename_all = "snake_case")
)]
pub enum StopReason {
    /// It ran for its duration.
    Completed,
    /// A fault stopped it.
    Fault(Fault),
}

/// What a run measured. Serialized as `ipmc run --json` prints it: these fields, `latency`
/// and `jitter` as `latency_ms` and `jitter_ms`, and `hold` with its `hold_s`
/// ([`HoldTime::seconds`] of `run_s`).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Summary {
    /// Why it ended.
    pub stop: StopReason,
    /// How long the run lasted (s, from its start to the stop).
    pub run_s: f64,
    /// The hold, as [`ipmc_control::metrics::hold_time`] measures a simulation (closed loop).
    pub hold: Option<HoldTime>,
    /// The band it was measured in (mm half-width at the final reference).
    pub band_mm: f64,
    /// Camera feedback: from a frame's arrival to its command written. Laser feedback: from
    /// the period's release to its command written.
    pub latency: Percentiles,
    /// Camera feedback: |frame interval − frame period| (the camera's jitter). Laser feedback:
    /// how late each period's wake came after its release (cyclictest's latency).
    pub jitter: Percentiles,
    /// Readings whose command was written after the next reading was due.
    pub deadline_misses: u64,
    /// Laser feedback: wakes more than 100 µs after their release time.
    pub late_wakes: u64,
    /// Laser feedback: periods in which no new telemetry had arrived (the last one was used).
    pub stale_readings: u64,
    /// Controller updates (frames or telemetry samples used).
    pub updates: u64,
    /// Camera frames received in the run.
    pub frames: u64,
    /// Frames the tracker lost.
    pub lost_frames: u64,
    /// Frames skipped (gaps in the source's indices and frames the reader dropped).
    pub dropped_frames: u64,
    /// Telemetry samples received in the run.
    pub telemetry: u64,
    /// Telemetry samples missing (gaps in their sequence numbers).
    pub telemetry_gaps: u64,
    /// The drive's count of bad frames it received.
    pub drive_rx_errors: u8,
    /// From the stop's cause to the drive's telemetry confirming 0 V (ms), `None` if no
    /// confirmation came within 100 ms.
    pub zero_after_ms: Option<f64>,
    /// The largest |voltage| the drive applied (V).
    pub peak_applied_v: f64,
    /// The voltage (V) and current (mA) in the last telemetry before the stop.
    pub final_applied_v: f64,
}

#[cfg(feature = "serde")]
impl serde::Serialize for Summary {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("Summary", 19)?;
        st.serialize_field("stop", &self.stop)?;
        st.serialize_field("run_s", &self.run_s)?;
        let hold = self.hold.map(|h| Hold {
            h,
            run_s: self.run_s,
        });
        st.serialize_field("hold", &hold)?;
        st.serialize_field("band_mm", &self.band_mm)?;
        st.serialize_field("latency_ms", &self.latency)?;
        st.serialize_field("jitter_ms", &self.jitter)?;
        st.serialize_field("deadline_misses", &self.deadline_misses)?;
        st.serialize_field("late_wakes", &self.late_wakes)?;
        st.serialize_field("stale_readings", &self.stale_readings)?;
        st.serialize_field("updates", &self.updates)?;
        st.serialize_field("frames", &self.frames)?;
        st.serialize_field("lost_frames", &self.lost_frames)?;
        st.serialize_field("dropped_frames", &self.dropped_frames)?;
        st.serialize_field("telemetry", &self.telemetry)?;
        st.serialize_field("telemetry_gaps", &self.telemetry_gaps)?;
        st.serialize_field("drive_rx_errors", &self.drive_rx_errors)?;
        st.serialize_field("zero_after_ms", &self.zero_after_ms)?;
        st.serialize_field("peak_applied_v", &self.peak_applied_v)?;
        st.serialize_field("final_applied_v", &self.final_applied_v)?;
        st.end()
    }
}

/// `Summary::hold` for serde, field by field, with the hold as one number (`hold_s`) over the
/// run's `run_s`.
#[cfg(feature = "serde")]
struct Hold {
    h: HoldTime,
    run_s: f64,
}

#[cfg(feature = "serde")]
impl serde::Serialize for Hold {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let h = &self.h;
        let mut st = s.serialize_struct("HoldTime", 6)?;
        st.serialize_field("settled_at_s", &h.settled_at_s)?;
        st.serialize_field("hold_time_s", &h.hold_time_s)?;
        st.serialize_field("held_to_end", &h.held_to_end)?;
        st.serialize_field("hold_s", &h.seconds(self.run_s))?;
        st.serialize_field("saturation_time_s", &h.saturation_time_s)?;
        st.serialize_field("first_saturation_s", &h.first_saturation_s)?;
        st.end()
    }
}

pub(super) fn empty_summary(band_mm: f64) -> Summary {
    Summary {
        stop: StopReason::Completed,
        run_s: 0.0,
        hold: None,
        band_mm,
        latency: Percentiles::default(),
        jitter: Percentiles::default(),
        deadline_misses: 0,
        late_wakes: 0,
        stale_readings: 0,
        updates: 0,
        frames: 0,
        lost_frames: 0,
        dropped_frames: 0,
        telemetry: 0,
        telemetry_gaps: 0,
        drive_rx_errors: 0,
        zero_after_ms: None,
        peak_applied_v: 0.0,
        final_applied_v: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles() {
        let mut h = Histogram::new();
        for k in 1..=100 {
            h.record(k as f64 * 0.1);
        }
        let s = h.summary();
        assert!((s.p50_ms - 5.0).abs() < 0.011, "{s:?}");
        assert!((s.p99_ms - 9.9).abs() < 0.011, "{s:?}");
        assert!((s.max_ms - 10.0).abs() < 1e-12);
        assert_eq!(s.count, 100);
    }
}

//! Run statistics (`trocar-vision run --stats FILE`, and the one-line summary on exit): frame
//! counts, rate, per-frame processing time from capture to the estimate being published, and,
//! when frames carry ground truth (synthetic sources), the published trocar's error.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use trocar_shared::{EstimateStatus, TrocarEstimate};

use crate::dataset::percentile;

/// Processing time capture → publish, ms (0 when no frame was processed).
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProcessingMs {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// ‖published position − true trocar‖ over the frames published as Tracking, mm.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrocarErrorMm {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
    pub n: u64,
}

#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStats {
    /// Frames the source delivered.
    pub frames: u64,
    pub tracking: u64,
    /// Lost estimates, unreadable frames included.
    pub lost: u64,
    /// Unreadable frames.
    pub errors: u64,
    pub duration_s: f64,
    /// frames / duration_s.
    pub fps: f64,
    pub processing_ms: ProcessingMs,
    /// None (null) when no frame carried truth.
    pub trocar_error_mm: Option<TrocarErrorMm>,
    /// What the recording wrote (None without `[recording]`).
    pub recording: Option<crate::recording::RecordingReport>,
    /// The clock exchange with the daemon (None over iceoryx2: one host, one clock).
    pub clock_sync: Option<crate::clock_client::ClockReport>,
    /// Frames published with a periodic respiratory model (docs/vision.md, "Respiratory motion
    /// predictor").
    #[serde(default)]
    pub breathing_model_frames: u64,
    /// What the pose refinement and the filter did over the run (None before the service
    /// fills it in).
    #[serde(default)]
    pub estimation: Option<EstimationReport>,
}

/// What vision's estimation learned and fell back to over a run.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimationReport {
    /// Poses refined on the image's edges, and poses whose refinement fell back to the corner
    /// pose (docs/vision.md, "Dense refinement after PnP").
    pub refined: u64,
    pub refine_fallbacks: u64,
    /// The filter's final scales of the pose covariance along its principal axes, smallest
    /// first (1: the covariance is as noisy as claimed; 16: the measurements are 4× noisier
    /// than it says; docs/vision.md, "Measurement noise matched to the innovations").
    pub noise_scale: [f64; 3],
}

impl RunStats {
    pub fn summary(&self) -> String {
        let p = &self.processing_ms;
        let mut s = format!(
            "vision: {} frames in {:.1} s ({:.1} fps), tracking {}, lost {}, errors {}; processing p50 {:.1} ms, p99 {:.1}, max {:.1}",
            self.frames, self.duration_s, self.fps, self.tracking, self.lost, self.errors, p.p50, p.p99, p.max
        );
        if let Some(e) = &self.trocar_error_mm {
            s += &format!(
                "; trocar error p50 {:.3} mm, p95 {:.3}, max {:.3} (n {})",
                e.p50, e.p95, e.max, e.n
            );
        }
        if let Some(e) = &self.estimation {
            s += &format!(
                "; refined {}, fell back {}; noise scale {:.1} / {:.1} / {:.1}",
                e.refined, e.refine_fallbacks, e.noise_scale[0], e.noise_scale[1], e.noise_scale[2]
            );
        }
        s += &format!("; breathing model on {} frames", self.breathing_model_frames);
        s
    }

    pub fn write_json(&self, path: &Path) -> anyhow::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self)? + "\n")
            .map_err(|e| anyhow::anyhow!("--stats {}: {e}", path.display()))
    }
}

/// Collects per-frame samples during a run (about 16 bytes per frame: 1 MB per 18 h at 30 fps).
#[derive(Debug)]
pub struct StatsRecorder {
    start_ns: u64,
    counts: RunStats,
    processing_ms: Vec<f64>,
    error_mm: Vec<f64>,
    with_truth: bool,
}

impl StatsRecorder {
    pub fn new(start_ns: u64) -> Self {
        StatsRecorder {
            start_ns,
            counts: RunStats::default(),
            processing_ms: Vec::new(),
            error_mm: Vec::new(),
            with_truth: false,
        }
    }

    /// A frame the source could not read (published as Lost).
    pub fn unreadable(&mut self) {
        self.counts.errors += 1;
        self.counts.lost += 1;
    }

    /// A processed frame: its published estimate, the truth if known, and when it was published.
    pub fn frame(&mut self, est: &TrocarEstimate, truth: Option<&Point3<f64>>, published_ns: u64) {
        self.counts.frames += 1;
        let tracking = est.status == EstimateStatus::Tracking.code();
        if tracking {
            self.counts.tracking += 1;
        } else if est.status == EstimateStatus::Lost.code() {
            self.counts.lost += 1;
        }
        if est.breathing.is_periodic() {
            self.counts.breathing_model_frames += 1;
        }
        self.processing_ms
            .push(published_ns.saturating_sub(est.capture_ns) as f64 * 1e-6);
        if let Some(t) = truth {
            self.with_truth = true;
            if tracking {
                self.error_mm.push((Point3::from(est.position_m) - t).norm() * 1e3);
            }
        }
    }

    pub fn finish(&self, end_ns: u64) -> RunStats {
        let duration_s = end_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
        let pct = |v: &[f64], p: f64| if v.is_empty() { 0.0 } else { percentile(v, p) };
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        RunStats {
            duration_s,
            fps: if duration_s > 0.0 {
                self.counts.frames as f64 / duration_s
            } else {
                0.0
            },
            processing_ms: ProcessingMs {
                p50: pct(&self.processing_ms, 50.0),
                p99: pct(&self.processing_ms, 99.0),
                max: max(&self.processing_ms),
            },
            trocar_error_mm: self.with_truth.then(|| TrocarErrorMm {
                p50: pct(&self.error_mm, 50.0),
                p95: pct(&self.error_mm, 95.0),
                max: max(&self.error_mm),
                n: self.error_mm.len() as u64,
            }),
            ..self.counts.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_percentiles_and_error_only_over_tracking_frames() {
        let mut r = StatsRecorder::new(1_000_000_000);
        let truth = Point3::new(0.5, 0.0, 0.1);
        for i in 0..10u64 {
            let est = TrocarEstimate {
                capture_ns: 1_000_000_000 + i * 100_000_000,
                position_m: [0.5 + i as f64 * 1e-4, 0.0, 0.1],
                status: if i == 9 {
                    EstimateStatus::Lost.code()
                } else {
                    EstimateStatus::Tracking.code()
                },
                // Three frames carry a periodic respiratory model.
                breathing: trocar_shared::messages::BreathingModel {
                    kind: u32::from(i % 3 == 0) * trocar_shared::respiration::MODEL_PERIODIC,
                    ..Default::default()
                },
                ..TrocarEstimate::default()
            };
            r.frame(&est, Some(&truth), est.capture_ns + (i + 1) * 1_000_000);
        }
        r.unreadable();
        let s = r.finish(2_000_000_000);
        assert_eq!((s.frames, s.tracking, s.lost, s.errors), (10, 9, 2, 1));
        assert_eq!(s.breathing_model_frames, 4, "frames 0, 3, 6 and 9");
        assert!((s.duration_s - 1.0).abs() < 1e-12 && (s.fps - 10.0).abs() < 1e-9);
        assert!((s.processing_ms.max - 10.0).abs() < 1e-9, "{:?}", s.processing_ms);
        let e = s.trocar_error_mm.unwrap();
        assert_eq!(e.n, 9);
        assert!((e.max - 0.8).abs() < 1e-9 && (e.p50 - 0.4).abs() < 1e-9, "{e:?}");
        assert!(s.summary().contains("trocar error p50 0.400 mm"), "{}", s.summary());
        assert!(StatsRecorder::new(0).finish(0).trocar_error_mm.is_none());
    }
}

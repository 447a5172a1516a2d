//! The robustness sweep: image conditions at increasing levels — occlusion by instruments and
//! hands ([`crate::occlusion`]), specular highlights, lighting gradients, motion blur along the
//! breathing direction, defocus — and what detection + pose make of each view: found or not,
//! the trocar error, and whether a found pose is an outlier (> [`OUTLIER_MM`] from the truth:
//! the failure that must never be published as `Tracking`).
//!
//! Every condition is added to the accuracy sweep's base degradation (noise σ = 2 grey levels,
//! Gaussian blur σ = 0.6 px). `cargo bench -p trocar-vision --bench robustness` runs it.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::board::Board;
use crate::dataset::percentile;
use crate::detect::Detector;
use crate::intrinsics::Intrinsics;
use crate::occlusion::{random_scene, OccluderKind};
use crate::pose::{estimate_checked_pose, PoseConfig};
use crate::refine::Refiner;
use crate::render::{Effects, Highlight, MotionBlur};

/// A found pose whose trocar is further than this from the truth is an outlier, mm.
pub const OUTLIER_MM: f64 = 5.0;

/// One kind of degradation; its level's unit is in [`Effect::unit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Effect {
    /// Shafts with rounded tips; level = share of markers hidden.
    Instruments,
    /// Gloved hands; level = share of markers hidden.
    Hand,
    /// A saturated glare ellipse (and one half its size); level = major semi-axis, mm on the board.
    Highlight,
    /// Linear brightness change across the image; level = relative change per image width.
    Gradient,
    /// Linear motion blur along the image direction of the board normal; level = length, px.
    MotionBlur,
    /// Disk blur; level = radius, px.
    Defocus,
}

impl Effect {
    pub const ALL: [Effect; 6] = [
        Effect::Instruments,
        Effect::Hand,
        Effect::Highlight,
        Effect::Gradient,
        Effect::MotionBlur,
        Effect::Defocus,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Effect::Instruments => "instruments",
            Effect::Hand => "hand",
            Effect::Highlight => "highlight",
            Effect::Gradient => "gradient",
            Effect::MotionBlur => "motion blur",
            Effect::Defocus => "defocus",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Effect::Instruments | Effect::Hand => "% markers hidden",
            Effect::Highlight => "mm semi-axis",
            Effect::Gradient => "per width",
            Effect::MotionBlur => "px length",
            Effect::Defocus => "px radius",
        }
    }

    /// The sweep's levels (0 = the base degradation alone).
    pub fn levels(self) -> &'static [f64] {
        match self {
            Effect::Instruments | Effect::Hand => &[0.15, 0.3, 0.45, 0.6],
            Effect::Highlight => &[10.0, 20.0, 40.0, 60.0],
            Effect::Gradient => &[0.5, 1.0, 1.5, 2.0],
            Effect::MotionBlur => &[2.0, 4.0, 8.0, 12.0, 16.0],
            Effect::Defocus => &[1.0, 2.0, 3.0, 4.0, 6.0],
        }
    }
}

/// The sweep's 21 views: 0.3 / 0.45 / 0.6 m × tilt 0, 30°, 55° about 3 axes.
pub fn sweep_views() -> Vec<crate::dataset::View> {
    crate::dataset::sweep_views(&[0.3, 0.45, 0.6], &[0.0, 30.0, 55.0], &[0.0, 120.0, 240.0])
}

/// Occlusion levels are met within ± this share of the markers.
pub const OCCLUSION_TOLERANCE: f64 = 0.075;

/// The base degradation of every sweep image.
pub fn base_effects(seed: u64) -> Effects {
    Effects {
        noise_sigma: 2.0,
        blur_sigma_px: 0.6,
        seed,
        ..Effects::default()
    }
}

/// The effects for one view of `board` at `t_cam_board` under `effect` at `level` (seeded),
/// and the share of markers hidden; None if no occlusion scene meets the level.
pub fn condition(
    board: &Board,
    intr: &Intrinsics,
    t_cam_board: &Isometry3<f64>,
    effect: Effect,
    level: f64,
    seed: u64,
) -> Option<(Effects, f64)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed0f_0cc1);
    let mut e = base_effects(seed);
    let mut share = 0.0;
    if level <= 0.0 {
        return Some((e, share));
    }
    let (w, h) = board.extent_m();
    let on_board =
        |rng: &mut rand_chacha::ChaCha8Rng| Point3::new(rng.random_range(0.0..w), rng.random_range(0.0..h), 0.0);
    match effect {
        Effect::Instruments | Effect::Hand => {
            let kind = if effect == Effect::Hand {
                OccluderKind::Hand
            } else {
                OccluderKind::Instrument
            };
            let scene = random_scene(board, kind, level, OCCLUSION_TOLERANCE, &mut rng)?;
            share = scene.share(board);
            e.occluders = scene.occluders(intr, t_cam_board);
        }
        Effect::Highlight => {
            for size in [1.0, 0.5] {
                let c = t_cam_board * on_board(&mut rng);
                let q = intr.project(&c.coords)?;
                let px_per_m = intr.fx / c.z;
                let a = level * 1e-3 * size * px_per_m;
                e.highlights.push(Highlight {
                    centre_px: [q.x, q.y],
                    semi_axes_px: [a, 0.6 * a],
                    angle_rad: rng.random_range(0.0..std::f64::consts::PI),
                    value: 255.0,
                    halo: 0.5,
                });
            }
        }
        Effect::Gradient => {
            let ang: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            e.gradient = [level * ang.cos(), level * ang.sin()];
        }
        Effect::MotionBlur => {
            e.motion_blur = Some(MotionBlur {
                length_px: level,
                angle_rad: breathing_direction(board, intr, t_cam_board),
            });
        }
        Effect::Defocus => e.defocus_radius_px = level,
    }
    Some((e, share))
}

/// Image direction (angle from +u) in which the board centre moves when the board moves along
/// its normal — the breathing direction of a board on the abdomen; vertical when the normal
/// points at the camera (a fronto-parallel board moves radially, not along a line).
pub fn breathing_direction(board: &Board, intr: &Intrinsics, t_cam_board: &Isometry3<f64>) -> f64 {
    let c = t_cam_board * board.centre_m();
    let n = t_cam_board.rotation * Vector3::z();
    match (intr.project(&c.coords), intr.project(&(c.coords + n * 0.01))) {
        (Some(a), Some(b)) if (b - a).norm() > 0.5 => (b.y - a.y).atan2(b.x - a.x),
        _ => std::f64::consts::FRAC_PI_2,
    }
}

/// What detection + pose made of one view.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A pose was reported; its trocar error.
    Found { error_mm: f64, markers: u32 },
    /// No pose (the reason).
    NotFound(String),
}

impl Outcome {
    pub fn is_outlier(&self) -> bool {
        matches!(self, Outcome::Found { error_mm, .. } if *error_mm > OUTLIER_MM)
    }
}

/// Detects and poses the board in `image` and compares the trocar with the truth.
pub fn evaluate(
    detector: &mut Detector,
    intr: &Intrinsics,
    cfg: &PoseConfig,
    image: &opencv::core::Mat,
    truth: &Isometry3<f64>,
    trocar_in_board: &Point3<f64>,
) -> Outcome {
    let det = match detector.detect(image, Some(intr)) {
        Ok(d) => d,
        Err(e) => return Outcome::NotFound(e.to_string()),
    };
    let Ok(mut refiner) = Refiner::new(detector.board()) else {
        return Outcome::NotFound("board edge model".into());
    };
    match estimate_checked_pose(image, &det, detector.board(), intr, cfg, &mut refiner, trocar_in_board) {
        Ok((p, _)) => Outcome::Found {
            error_mm: ((truth * trocar_in_board) - (p.t_cam_board * trocar_in_board)).norm() * 1e3,
            markers: p.markers_used,
        },
        Err(e) => Outcome::NotFound(e.to_string()),
    }
}

/// The outcomes of one (effect, level) over the sweep's views.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub views: usize,
    pub found: usize,
    pub outliers: usize,
    pub errors_mm: Vec<f64>,
    pub shares: Vec<f64>,
}

impl Summary {
    pub fn add(&mut self, outcome: &Outcome, share: f64) {
        self.views += 1;
        self.shares.push(share);
        if let Outcome::Found { error_mm, .. } = outcome {
            self.found += 1;
            self.errors_mm.push(*error_mm);
            self.outliers += usize::from(outcome.is_outlier());
        }
    }

    pub fn detection_rate(&self) -> f64 {
        self.found as f64 / self.views.max(1) as f64
    }

    /// Outliers per view.
    pub fn outlier_rate(&self) -> f64 {
        self.outliers as f64 / self.views.max(1) as f64
    }

    /// `| effect | level | hidden % | views | detected % | p50 mm | p95 mm | outliers % |`
    pub fn markdown_row(&self, effect: &str, level: &str) -> String {
        let mean_share = self.shares.iter().sum::<f64>() / self.shares.len().max(1) as f64;
        format!(
            "| {effect} | {level} | {:.0} | {} | {:.1} | {:.3} | {:.3} | {:.1} |",
            mean_share * 100.0,
            self.views,
            self.detection_rate() * 100.0,
            percentile(&self.errors_mm, 50.0),
            percentile(&self.errors_mm, 95.0),
            self.outlier_rate() * 100.0
        )
    }
}

/// The Markdown header matching [`Summary::markdown_row`].
pub const MARKDOWN_HEADER: &str = "| effect | level | hidden % | views | detected % | trocar mm p50 | p95 | outliers % |\n|---|---|---|---|---|---|---|---|";

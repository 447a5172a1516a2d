//! `trocar-vision run` configuration (TOML), validated on load; every error names the field.
//! Relative file paths are resolved against the config file's folder.
//!
//! ```toml
//! intrinsics = "camera.yaml"          # ROS camera_info or OpenCV FileStorage YAML
//! transport = "transport.toml"        # trocar-shared transport config (optional)
//! path_republish_mm = 0.5             # republish TaskPaths when the board moved > this (or 0.1°)
//! [source]                            # kind = camera | video | folder | synthetic
//! kind = "synthetic"
//! fps = 30.0
//! [source.world]                      # optional: follow the simulator's true trocar (world.rs)
//! iox_prefix = "trocar-world"
//! board_rotation_xyzw = [1.0, 0.0, 0.0, 0.0]
//! wait_s = 10.0
//! [board]                             # see BoardSpec
//! kind = "grid"
//! dictionary = "DICT_5X5_100"
//! markers_x = 5
//! markers_y = 7
//! marker_length_m = 0.03
//! separation_m = 0.006
//! [trocar]
//! offset_board_m = [0.087, 0.286, 0.0]
//! [pose.refine]                       # edge refinement after PnP (refine.rs); on by default
//! enabled = true                      # false: publish the IPPE + LM corner pose
//! [camera_pose]                       # T_base_cam from the hand-eye calibration
//! translation_m = [0.6, 0.0, 1.0]
//! rotation_xyzw = [1.0, 0.0, 0.0, 0.0]
//! [[paths]]
//! name = "half_ellipse"
//! shape = "half_ellipse"
//! width_m = 0.15
//! height_m = 0.08
//! [overlay]                           # video, png_dir, window, tip_history, and the report strip:
//! strip = "strip.png"
//! strip_frames = 6
//! strip_every_s = 5.0
//! [recording]                         # MCAP file and/or live Foxglove view (recording.rs)
//! mcap = "vision.mcap"
//! live = "127.0.0.1:8766"
//! image_hz = 10.0
//! jpeg_quality = 85
//! base_frame = "lwr_base"
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

use crate::board::BoardSpec;
use crate::dataset::View;
use crate::detect::DetectorConfig;
use crate::filter::FilterConfig;
use crate::paths::{PathShape, TaskPathSpec};
use crate::phantom::Breathing;
use crate::pose::PoseConfig;
use crate::recording::RecordingConfig;
use crate::render::Effects;
use crate::world::WorldConfig;

// Parsed once at start-up: the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    /// V4L2 device `/dev/video<device>`.
    Camera {
        #[serde(default)]
        device: i32,
        width: Option<u32>,
        height: Option<u32>,
    },
    Video {
        path: PathBuf,
    },
    /// Images (png, jpg, bmp, tif) in name order.
    Folder {
        path: PathBuf,
        #[serde(default = "default_fps")]
        fps: f64,
    },
    Synthetic {
        #[serde(default = "default_fps")]
        fps: f64,
        /// 0 = endless.
        #[serde(default)]
        frames: u64,
        #[serde(default = "default_rest")]
        rest: View,
        #[serde(default)]
        breathing: Breathing,
        #[serde(default)]
        effects: Effects,
        /// Edge-pixel model of the renderer: 0 = the exact area the pixel sees (the default, as a
        /// real sensor integrates), S = 1..=16 = S × S point samples (cheaper for S ≤ 2, but
        /// snaps edges to a 1/S px grid: docs/vision.md, "Renderer").
        #[serde(default = "default_supersample")]
        supersample: usize,
        /// Pace frames at `fps` in real time (false: as fast as possible).
        #[serde(default = "default_true")]
        realtime: bool,
        /// Follow a simulated world instead of the breathing phantom (`rest` and `breathing`
        /// are then ignored).
        #[serde(default)]
        world: Option<WorldConfig>,
    },
}

fn default_fps() -> f64 {
    30.0
}
fn default_rest() -> View {
    View::new(0.4, 20.0, 30.0)
}
fn default_supersample() -> usize {
    crate::render::EXACT_AREA
}
fn default_true() -> bool {
    true
}
fn default_path_republish_mm() -> f64 {
    0.5
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrocarConfig {
    /// Trocar in the board frame (4.6 convention), m. None: the default 4 cm below the board.
    pub offset_board_m: Option<[f64; 3]>,
}

/// T_base_cam as translation + unit quaternion (x, y, z, w), or a row-major 4 × 4 matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraPoseConfig {
    #[serde(default)]
    pub translation_m: [f64; 3],
    #[serde(default = "identity_xyzw")]
    pub rotation_xyzw: [f64; 4],
    pub matrix: Option<[[f64; 4]; 4]>,
}

fn identity_xyzw() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl Default for CameraPoseConfig {
    fn default() -> Self {
        CameraPoseConfig {
            translation_m: [0.0; 3],
            rotation_xyzw: identity_xyzw(),
            matrix: None,
        }
    }
}

impl CameraPoseConfig {
    pub fn isometry(&self) -> Result<Isometry3<f64>, FieldError> {
        if let Some(m) = &self.matrix {
            let r = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
            if (r.transpose() * r - nalgebra::Matrix3::identity()).norm() > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6
            {
                return fail(
                    "camera_pose.matrix",
                    "the 3 × 3 block must be a rotation (orthonormal, det 1)",
                );
            }
            if m[3] != [0.0, 0.0, 0.0, 1.0] {
                return fail("camera_pose.matrix", "last row must be [0, 0, 0, 1]");
            }
            return Ok(crate::dataset::isometry_from_rows(m));
        }
        let rotation = unit_quaternion(self.rotation_xyzw, "camera_pose.rotation_xyzw")?;
        if !self.translation_m.iter().all(|v| v.is_finite()) {
            return fail("camera_pose.translation_m", "must be finite");
        }
        Ok(Isometry3::from_parts(Translation3::from(self.translation_m), rotation))
    }
}

/// A rotation given as (x, y, z, w); `field` names it in the error.
pub fn unit_quaternion(xyzw: [f64; 4], field: &str) -> Result<UnitQuaternion<f64>, FieldError> {
    let [x, y, z, w] = xyzw;
    let q = Quaternion::new(w, x, y, z);
    if q.norm().is_nan() || (q.norm() - 1.0).abs() >= 1e-6 {
        return fail(field, format!("must be a unit quaternion (norm {})", q.norm()));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OverlayConfig {
    /// Write the overlay video here (MJPG AVI).
    pub video: Option<PathBuf>,
    /// Write every overlay frame as PNG into this folder.
    pub png_dir: Option<PathBuf>,
    /// Show a window: "auto" (when $DISPLAY or $WAYLAND_DISPLAY is set), "on", "off".
    pub window: String,
    /// Tip-path points kept for drawing.
    pub tip_history: usize,
    /// Write a frame strip for reports here (PNG): overlay frames every `strip_every_s`.
    pub strip: Option<PathBuf>,
    /// Frames in the strip, 1..=24.
    pub strip_frames: usize,
    /// Capture-time spacing of the strip frames, s.
    pub strip_every_s: f64,
}

impl Default for OverlayConfig {
    fn default() -> Self {
        OverlayConfig {
            video: None,
            png_dir: None,
            window: "auto".into(),
            tip_history: 600,
            strip: None,
            strip_frames: 6,
            strip_every_s: 5.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    pub intrinsics: PathBuf,
    /// Republish the task paths when the board moved more than this, mm (or 0.1°).
    #[serde(default = "default_path_republish_mm")]
    pub path_republish_mm: f64,
    pub transport: Option<PathBuf>,
    pub source: SourceConfig,
    pub board: BoardSpec,
    #[serde(default)]
    pub trocar: TrocarConfig,
    #[serde(default)]
    pub camera_pose: CameraPoseConfig,
    #[serde(default)]
    pub detector: DetectorConfig,
    #[serde(default)]
    pub pose: PoseConfig,
    #[serde(default)]
    pub filter: FilterConfig,
    #[serde(default)]
    pub paths: Vec<TaskPathSpec>,
    #[serde(default)]
    pub overlay: OverlayConfig,
    #[serde(default)]
    pub recording: RecordingConfig,
}

impl VisionConfig {
    /// Reads, parses and validates `path`; relative paths are resolved against its folder. Every
    /// error names `path`.
    pub fn load(path: &Path) -> Result<Self, FieldError> {
        let text = std::fs::read_to_string(path).map_err(|e| FieldError::read(path, &e))?;
        let mut cfg = Self::from_toml(&text).map_err(|e| e.in_file(path))?;
        let base = path.parent().unwrap_or(Path::new("."));
        cfg.resolve_paths(base);
        Ok(cfg)
    }

    /// Parses and validates; the error names the field.
    pub fn from_toml(text: &str) -> Result<Self, FieldError> {
        let cfg: VisionConfig = toml::from_str(text).map_err(|e| FieldError::from_toml(text, &e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        fix(&mut self.intrinsics);
        if let Some(t) = &mut self.transport {
            fix(t);
        }
        match &mut self.source {
            SourceConfig::Video { path } | SourceConfig::Folder { path, .. } => fix(path),
            _ => {}
        }
        for p in &mut self.paths {
            if let PathShape::Polyline { file } = &mut p.shape {
                fix(file);
            }
        }
        for p in [
            &mut self.overlay.video,
            &mut self.overlay.png_dir,
            &mut self.overlay.strip,
            &mut self.recording.mcap,
        ]
        .into_iter()
        .flatten()
        {
            fix(p);
        }
    }

    /// Every rule of every section; the error names the dotted field.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.board.validate().map_err(|e| match e {
            crate::board::BoardError::Field { field, reason } => FieldError::new(field, reason).under("board"),
            e => FieldError::new("board", e.to_string()),
        })?;
        self.detector.validate()?;
        self.pose.validate()?;
        self.filter.validate()?;
        self.camera_pose.isometry()?;
        self.recording.validate()?;
        if let Some(o) = self.trocar.offset_board_m {
            if !o.iter().all(|v| v.is_finite() && v.abs() < 2.0) {
                return fail("trocar.offset_board_m", "must be finite and within ±2 m");
            }
        }
        match &self.source {
            SourceConfig::Folder { fps, .. } | SourceConfig::Synthetic { fps, .. }
                if !(*fps > 0.0 && *fps <= 1000.0) =>
            {
                return fail("source.fps", format!("must be in (0, 1000] (got {fps})"));
            }
            SourceConfig::Synthetic { supersample, .. } if !(0..=16).contains(supersample) => {
                return fail(
                    "source.supersample",
                    format!("must be 0 (exact pixel area) or 1..=16 point samples per axis (got {supersample})"),
                );
            }
            SourceConfig::Camera { device, .. } if *device < 0 => return fail("source.device", "must be >= 0"),
            SourceConfig::Synthetic { world: Some(w), .. } => w.validate()?,
            _ => {}
        }
        if !(self.path_republish_mm > 0.0 && self.path_republish_mm.is_finite()) {
            return fail(
                "path_republish_mm",
                format!("must be > 0 (got {})", self.path_republish_mm),
            );
        }
        if !(1..=24).contains(&self.overlay.strip_frames) {
            return fail(
                "overlay.strip_frames",
                format!("must be in 1..=24 (got {})", self.overlay.strip_frames),
            );
        }
        if !(self.overlay.strip_every_s > 0.0 && self.overlay.strip_every_s.is_finite()) {
            return fail(
                "overlay.strip_every_s",
                format!("must be > 0 (got {})", self.overlay.strip_every_s),
            );
        }
        if !matches!(self.overlay.window.as_str(), "auto" | "on" | "off") {
            return fail(
                "overlay.window",
                format!("must be auto, on or off (got `{}`)", self.overlay.window),
            );
        }
        let mut names = std::collections::HashSet::new();
        for p in &self.paths {
            if !names.insert(&p.name) {
                return fail("paths", format!("duplicate name `{}`", p.name));
            }
            if !matches!(p.shape, PathShape::Polyline { .. }) {
                p.points_board().map_err(|e| FieldError::new("paths", e.to_string()))?;
            }
        }
        Ok(())
    }

    pub fn trocar_in_board(&self, board: &crate::board::Board) -> Point3<f64> {
        self.trocar
            .offset_board_m
            .map(Point3::from)
            .unwrap_or_else(|| crate::dataset::default_trocar_in_board(board))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
intrinsics = "cam.yaml"
[source]
kind = "synthetic"
[board]
kind = "grid"
dictionary = "DICT_5X5_100"
markers_x = 5
markers_y = 7
marker_length_m = 0.03
separation_m = 0.006
"#;

    #[test]
    fn minimal_config_parses_with_defaults() {
        let c = VisionConfig::from_toml(BASE).unwrap();
        assert_eq!(c.filter, FilterConfig::default());
        assert!(c.camera_pose.isometry().unwrap().translation.vector.norm() == 0.0);
    }

    /// The error text of a config that must be refused.
    fn refused(text: &str) -> String {
        VisionConfig::from_toml(text).unwrap_err().to_string()
    }

    #[test]
    fn the_edge_refinement_is_on_by_default_and_its_fields_are_named() {
        let c = VisionConfig::from_toml(BASE).unwrap();
        assert!(c.pose.refine.enabled);
        let c = VisionConfig::from_toml(&format!("{BASE}[pose.refine]\nenabled = false\n")).unwrap();
        assert!(!c.pose.refine.enabled);
        let e = refused(&format!("{BASE}[pose.refine]\nmax_search_px = 0.2\n"));
        assert!(e.contains("pose.refine.max_search_px"), "{e}");
        let e = refused(&format!("{BASE}[pose.refine]\nbogus = 1\n"));
        assert!(e.contains("bogus"), "{e}");
    }

    #[test]
    fn errors_name_the_field() {
        let e = refused(&format!("{BASE}[filter]\nprocess_noise = -1.0\n"));
        assert!(e.contains("filter.process_noise"), "{e}");
        let e = refused(&format!("{BASE}[camera_pose]\nrotation_xyzw = [1.0, 1.0, 0.0, 0.0]\n"));
        assert!(e.contains("camera_pose.rotation_xyzw"), "{e}");
        let e = refused(&BASE.replace("DICT_5X5_100", "DICT_FOO"));
        assert!(e.contains("dictionary"), "{e}");
        let e = refused(&format!("{BASE}[detector]\nbogus = 1\n"));
        assert!(e.contains("bogus"), "{e}");
        let e = refused(&BASE.replace("intrinsics = \"cam.yaml\"\n", ""));
        assert!(e.contains("intrinsics"), "{e}");
        let e = refused(&format!("path_republish_mm = 0.0\n{BASE}"));
        assert!(e.contains("path_republish_mm: must be > 0"), "{e}");
        let e = refused(&format!("{BASE}[overlay]\nstrip_frames = 25\n"));
        assert!(e.contains("overlay.strip_frames: must be in 1..=24"), "{e}");
        let e = refused(&format!("{BASE}[overlay]\nstrip_every_s = 0.0\n"));
        assert!(e.contains("overlay.strip_every_s: must be > 0"), "{e}");
        let e = refused(&BASE.replace(
            "kind = \"synthetic\"",
            "kind = \"synthetic\"\n[source.world]\nwait_s = -1.0",
        ));
        assert!(e.contains("source.world.wait_s: must be > 0"), "{e}");
        let e = refused(&BASE.replace("kind = \"synthetic\"", "kind = \"synthetic\"\nsupersample = 17"));
        assert!(
            e.contains("source.supersample: must be 0 (exact pixel area) or 1..=16"),
            "{e}"
        );
        // The breathing filter's keys, each with the value its rule refuses.
        for (key, value, rule) in [
            (
                "reject_chi2",
                "10.0",
                "filter.reject_chi2: must be finite and >= gate_chi2",
            ),
            (
                "noise_scale_frames",
                "0.5",
                "filter.noise_scale_frames: must be finite and >= 1",
            ),
            (
                "noise_scale_max",
                "nan",
                "filter.noise_scale_max: must be finite and >= 1",
            ),
            (
                "process_noise_aided",
                "0.0",
                "filter.process_noise_aided: must be finite and > 0",
            ),
            (
                "max_consecutive_rejects",
                "0",
                "filter.max_consecutive_rejects: must be >= 1",
            ),
        ] {
            let e = refused(&format!("{BASE}[filter]\n{key} = {value}\n"));
            assert!(e.contains(rule), "{key} = {value}: {e}");
        }
    }

    #[test]
    fn the_synthetic_camera_integrates_exact_pixel_areas_by_default() {
        let c = VisionConfig::from_toml(BASE).unwrap();
        let SourceConfig::Synthetic { supersample, .. } = c.source else {
            panic!("{:?}", c.source)
        };
        assert_eq!(supersample, crate::render::EXACT_AREA);
    }

    #[test]
    fn world_table_and_new_keys_parse_with_defaults() {
        let c = VisionConfig::from_toml(&BASE.replace("kind = \"synthetic\"", "kind = \"synthetic\"\n[source.world]"))
            .unwrap();
        let SourceConfig::Synthetic { world: Some(w), .. } = &c.source else {
            panic!("no world: {:?}", c.source)
        };
        assert_eq!(*w, WorldConfig::default());
        assert_eq!(c.path_republish_mm, 0.5);
        assert_eq!(
            (
                c.overlay.strip.as_ref(),
                c.overlay.strip_frames,
                c.overlay.strip_every_s
            ),
            (None, 6, 5.0)
        );
    }
}

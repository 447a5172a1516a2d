//! The robot described once: besides its URDF, base and tip (which choose the chain), an arm
//! names its flange (where the tool is held) and the shoulder, elbow and wrist whose plane
//! defines the swivel angle. The names are resolved into the [`Model`] when it is built, so
//! the controllers, the simulator and the daemon read the same frames from the one model they
//! share, and a second 7-DoF arm is a scenario change (`[robot]` `flange`, `shoulder`,
//! `elbow`, `wrist`), not a code change.

use crate::{FrameId, Model, ModelError, SwivelFrames};

/// The arm's frame names (URDF link names).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArmFrameNames {
    /// Where the tool is mounted: the shaft runs from here to the tip.
    pub flange: String,
    /// Shoulder S, elbow E and wrist W of the swivel angle (001 Sec. II-A.4).
    pub shoulder: String,
    /// The elbow E, where a nurse pushes and the swivel safety force acts.
    pub elbow: String,
    /// The wrist centre W, on the tool axis for the LWR4+.
    pub wrist: String,
}

impl ArmFrameNames {
    /// The shipped LWR4+ (`robots/lwr4plus.urdf`).
    pub fn lwr4plus() -> Self {
        Self {
            flange: crate::LWR4PLUS_FLANGE.into(),
            shoulder: crate::LWR4PLUS_SHOULDER.into(),
            elbow: crate::LWR4PLUS_ELBOW.into(),
            wrist: crate::LWR4PLUS_WRIST.into(),
        }
    }
}

/// The arm's frames resolved in a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmFrameIds {
    /// The tool tip (the chain's tip).
    pub tip: FrameId,
    /// The flange.
    pub flange: FrameId,
    /// Shoulder, elbow and wrist, as [`Model::swivel`] takes them.
    pub swivel: SwivelFrames,
}

impl<const N: usize> Model<N> {
    /// This model with its arm frames named; fails with `UnknownFrame` naming the first name
    /// that is not a link of the chain.
    pub fn with_arm_frames(mut self, names: &ArmFrameNames) -> Result<Self, ModelError> {
        self.arm = Some(ArmFrameIds {
            tip: self.tip_frame(),
            flange: self.frame_id(&names.flange)?,
            swivel: self.swivel_frames(&names.shoulder, &names.elbow, &names.wrist)?,
        });
        Ok(self)
    }

    /// The arm frames set by [`Model::with_arm_frames`]; without them, `UnknownFrame` names
    /// what is missing.
    pub fn arm_frames(&self) -> Result<ArmFrameIds, ModelError> {
        self.arm.ok_or_else(|| ModelError::UnknownFrame {
            frame: "arm frames (flange, shoulder, elbow, wrist) were never named for this model".into(),
        })
    }
}

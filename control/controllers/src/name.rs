//! The controllers by name: one enum for config files (serde), command lines (clap), the wire
//! (`trocar_shared::ControllerKind`) and [`ControllerName::build`]. Names cannot drift between
//! those places, and an unknown name is an error that lists the known ones.

use crate::compliance::PoseCompliance;
use crate::decoupled::DecoupledAdmittance;
use crate::gains::{parse_gains, GainsError};
use crate::hierarchical::HierarchicalRcm;
use crate::interface::Controller;
use crate::registry::GravityComp;
use serde::{Deserialize, Serialize};
use trocar_model::Model;
use trocar_shared::ControllerKind;

/// A controller of the three papers (or hands-on gravity compensation).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    strum::EnumIter,
    strum::EnumString,
    strum::IntoStaticStr,
    strum::Display,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum ControllerName {
    /// Hands-on mode: τ_d = 0, the KRC's gravity compensation holds the arm (002 Fig. 6 step 1).
    GravityComp,
    /// 000's baseline \[10\]: tip admittance + wrist spring to the RCM target in the null space.
    Decoupled,
    /// 000 eqs. 32–33: decoupled + RBF neural offset.
    NeuralAdmittance,
    /// 001's baseline (Sandoval et al.): tip impedance + RCM wrist task in the 1st null space.
    Dcac,
    /// 001: DCAC + decoupled adaptive fuzzy compensators + swivel safety in the 2nd null space.
    Ihrcc,
    /// 002's baseline: 6-D Cartesian compliance with online RCM orientation planning.
    Ccc,
    /// 002: CCC + swivel safety force in the null space + MIMO adaptive fuzzy compensator.
    Secs,
}

impl ControllerName {
    /// Every controller, in the order of the papers' tables.
    pub fn all() -> impl Iterator<Item = ControllerName> {
        <Self as strum::IntoEnumIterator>::iter()
    }

    /// The kebab-case name of config files and command lines.
    pub fn as_str(self) -> &'static str {
        self.into()
    }

    /// Every name, comma-separated (for error messages).
    pub fn known() -> String {
        Self::all().map(Self::as_str).collect::<Vec<_>>().join(", ")
    }

    /// Parse a name; the error names the known ones.
    pub fn parse(name: &str) -> Result<Self, GainsError> {
        name.parse()
            .map_err(|_| GainsError::UnknownController(name.to_string()))
    }

    /// One line for `--help` texts and docs.
    pub fn summary(self) -> &'static str {
        match self {
            Self::GravityComp => {
                "hands-on mode: τ_d = 0, the KRC's gravity compensation holds the arm (002 Fig. 6 step 1)"
            }
            Self::Decoupled => "000's baseline [10]: tip admittance + wrist spring to the RCM target in the null space",
            Self::NeuralAdmittance => "000 eqs. 32–33: decoupled + RBF neural offset",
            Self::Dcac => "001's baseline (Sandoval et al.): tip impedance + RCM wrist task in the 1st null space",
            Self::Ihrcc => "001: DCAC + decoupled adaptive fuzzy compensators + swivel safety in the 2nd null space",
            Self::Ccc => "002's baseline: 6-D Cartesian compliance with online RCM orientation planning",
            Self::Secs => "002: CCC + swivel safety force in the null space + MIMO adaptive fuzzy compensator",
        }
    }

    /// The code telemetry carries for this controller.
    pub fn wire_code(self) -> ControllerKind {
        match self {
            Self::GravityComp => ControllerKind::None,
            Self::Decoupled => ControllerKind::DecoupledNullspace,
            Self::NeuralAdmittance => ControllerKind::NeuralAdmittance,
            Self::Dcac => ControllerKind::Dcac,
            Self::Ihrcc => ControllerKind::Ihrcc,
            Self::Ccc => ControllerKind::Ccc,
            Self::Secs => ControllerKind::Secs,
        }
    }

    /// Build the controller on its own `model` with `gains` (`None`: the paper's defaults).
    /// Set-up time: it may allocate.
    pub fn build(self, gains: Option<&toml::Table>, model: Model<7>) -> Result<Box<dyn Controller + Send>, GainsError> {
        let model_error = |e: trocar_model::ModelError| GainsError::Invalid {
            field: "model".into(),
            rule: e.to_string(),
        };
        Ok(match self {
            Self::GravityComp => Box::new(GravityComp),
            Self::Decoupled => {
                Box::new(DecoupledAdmittance::new(model, parse_gains(gains)?, false).map_err(model_error)?)
            }
            Self::NeuralAdmittance => {
                Box::new(DecoupledAdmittance::new(model, parse_gains(gains)?, true).map_err(model_error)?)
            }
            Self::Dcac => Box::new(HierarchicalRcm::new(&model, parse_gains(gains)?, false).map_err(model_error)?),
            Self::Ihrcc => Box::new(HierarchicalRcm::new(&model, parse_gains(gains)?, true).map_err(model_error)?),
            Self::Ccc => Box::new(PoseCompliance::new(&model, parse_gains(gains)?, false).map_err(model_error)?),
            Self::Secs => Box::new(PoseCompliance::new(&model, parse_gains(gains)?, true).map_err(model_error)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_clap_and_the_wire() {
        let mut codes = std::collections::BTreeSet::new();
        for name in ControllerName::all() {
            let s = name.as_str();
            assert_eq!(ControllerName::parse(s).unwrap(), name);
            let toml_value: ControllerName = serde_json::from_value(serde_json::json!(s)).unwrap();
            assert_eq!(toml_value, name);
            assert_eq!(<ControllerName as clap::ValueEnum>::from_str(s, false).unwrap(), name);
            assert!(codes.insert(name.wire_code().code()), "{s}: wire code used twice");
            assert!(!name.summary().is_empty());
        }
    }

    #[test]
    fn an_unknown_name_is_an_error_that_lists_the_known_ones() {
        let e = ControllerName::parse("joint-pd").unwrap_err().to_string();
        assert!(
            e.contains("joint-pd") && e.contains("ihrcc") && e.contains("gravity-comp"),
            "{e}"
        );
        assert!(
            !e.contains("joint-pd-gravity"),
            "a name the registry cannot build is not listed: {e}"
        );
    }
}

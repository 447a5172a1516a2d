//! `trocar-control reproduce`: every paper's experiment on the simulator, one Markdown report.
//!
//! Each experiment is a shipped scenario (`scenarios/`) run with the controllers the paper
//! compares, with the paper's gains (the controllers' defaults). The report puts our numbers
//! next to the paper's where the paper prints them (000 Table I) and links the plots of every run.
//! Every table reports stability next to accuracy (torque saturation, velocity limit, end stops,
//! chatter) and marks the runs the sweep's divergence rule calls unstable; an optional section
//! summarises a robustness sweep of every shipped gain set (`--sweep-runs`).

use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::runner::run_with_controller;
use trocar_sim::sweep::{divergence, Distribution, GainSet, SweepReport};
use trocar_sim::{RunOptions, Scenario};

/// One comparison of a paper.
pub struct Experiment {
    pub id: &'static str,
    pub paper: &'static str,
    pub title: &'static str,
    pub scenario: &'static str,
    pub controllers: &'static [Variant],
    /// 000 Table I numbers for (baseline, compensated), as printed (units as in the paper).
    pub paper_numbers: Option<PaperRow>,
    /// What the paper claims here and whether our runs show it (None: not a paper experiment).
    pub claim: Option<&'static Claim>,
    /// Gain sets kept out of the results table because they diverge on this experiment by a
    /// known, documented cause: run and reported apart, so that the finding stays visible and a
    /// fix shows (their own test pins the divergence).
    pub known_failures: &'static [Variant],
    /// Why [`Experiment::known_failures`] diverge (one sentence for the report).
    pub known_failures_why: &'static str,
}

/// A paper's claim on an experiment: the ratios the report prints and our verdict, which the
/// claims tests enforce with their margins (control/sim/tests/claims_*.rs, controller_claims.rs).
pub struct Claim {
    /// The claim, in the paper's words where it has them.
    pub paper_says: &'static str,
    /// `(proposed, baseline)` labels: the report prints proposed / baseline of each metric.
    pub pairs: &'static [(&'static str, &'static str)],
    /// Whether the claim reproduces, with the test that says so; where it does not, why.
    pub verdict: &'static str,
}

/// A controller with its gains: `gains` is TOML for `[controller.gains]` ("" = the paper's).
#[derive(Clone, Copy)]
pub struct Variant {
    pub label: &'static str,
    pub name: &'static str,
    pub gains: &'static str,
}

const fn paper(name: &'static str) -> Variant {
    Variant {
        label: name,
        name,
        gains: "",
    }
}

#[derive(Clone, Copy)]
pub struct PaperRow {
    pub trajectory_rmse: (f64, f64),
    pub trajectory_max: (f64, f64),
    pub rcm_rmse: (f64, f64),
    pub rcm_max: (f64, f64),
}

const TABLE_I_LINE: PaperRow = PaperRow {
    trajectory_rmse: (0.058, 0.009),
    trajectory_max: (4.135, 2.611),
    rcm_rmse: (0.260, 0.230),
    rcm_max: (19.131, 16.951),
};
const TABLE_I_SINE: PaperRow = PaperRow {
    trajectory_rmse: (0.073, 0.030),
    trajectory_max: (4.719, 1.787),
    rcm_rmse: (0.329, 0.302),
    rcm_max: (19.759, 17.709),
};
const TABLE_I_HELIX: PaperRow = PaperRow {
    trajectory_rmse: (0.095, 0.059),
    trajectory_max: (5.159, 2.616),
    rcm_rmse: (0.422, 0.398),
    rcm_max: (19.199, 18.55),
};

/// 000: the paper's pair and the ablations of docs/controllers.md ("Neural admittance and
/// decoupled"): the compensator off (γ = 0), the wrist network (not in 000), the RBF inputs
/// unscaled (metres, m/s, as the centres −3 … 3.5 would read them literally), and the baseline with
/// the whole observer torque read as a tip force (the shaft force then drives the admittance).
const NEURAL: &[Variant] = &[
    paper("decoupled"),
    paper("neural-admittance"),
    Variant {
        label: "neural-admittance (compensator off)",
        name: "neural-admittance",
        gains: "rbf_rate = 0.0\n",
    },
    Variant {
        label: "neural-admittance (wrist RBF)",
        name: "neural-admittance",
        gains: "rbf_on_wrist = true\n",
    },
    Variant {
        label: "neural-admittance (unscaled inputs)",
        name: "neural-admittance",
        gains: "rbf_position_scale_m = 1.0\nrbf_velocity_scale_m_s = 1.0\n",
    },
    Variant {
        label: "decoupled (shaft force in admittance)",
        name: "decoupled",
        gains: "admittance_excludes_shaft_force = false\n",
    },
];
/// 001's comparison and its ablation: `ihrcc` without the fuzzy compensators (τ_T2, τ_N12) is
/// DCAC plus the swivel term (docs/controllers.md, "IHRCC and DCAC").
const HUMAN_ROBOT: &[Variant] = &[
    paper("dcac"),
    paper("ihrcc"),
    Variant {
        label: "ihrcc (no compensator)",
        name: "ihrcc",
        gains: "compensator = false\n",
    },
    Variant {
        label: IHRCC_FAST_RCM_LABEL,
        name: "ihrcc",
        gains: IHRCC_FAST_RCM,
    },
];

/// Label of [`IHRCC_FAST_RCM`] in docs/results.md.
pub const IHRCC_FAST_RCM_LABEL: &str = "ihrcc (fast RCM adaptation)";

pub use trocar_controllers::gains::IHRCC_FAST_RCM;
const SAFETY: &[Variant] = &[paper("ccc"), paper("secs")];
/// Every controller with the papers' gains, `ihrcc` with a stiffer RCM task and swivel spring,
/// and [`SECS_GOALS`], the gain set that meets the goals; docs/results.md says which goals each
/// meets.
/// `ihrcc (stiff)` (stiff tip and RCM tasks, 15 000 N/m, the demo's set until session 13) was
/// removed: in the hardware envelope it saturates the torque in 95 % of the cycles (tip error
/// 60 mm; control/cli/tests/envelope_gains.rs), and so does the same structure at the KRC's
/// 5 000 N/m.
const GOALS: &[Variant] = &[
    paper("decoupled"),
    paper("neural-admittance"),
    paper("dcac"),
    paper("ihrcc"),
    paper("ccc"),
    paper("secs"),
    Variant {
        label: "ihrcc (tuned)",
        name: "ihrcc",
        gains: "rcm_stiffness = [3000.0, 3000.0, 3000.0]\nrcm_damping = [30.0, 30.0, 30.0]\nfuzzy.bound = [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]\nswivel.k_psi = 600.0\nswivel.d_psi = 20.0\n",
    },
    Variant {
        label: IHRCC_FAST_RCM_LABEL,
        name: "ihrcc",
        gains: IHRCC_FAST_RCM,
    },
    Variant {
        label: SECS_GOALS_LABEL,
        name: "secs",
        gains: SECS_GOALS,
    },
    SECS_VISION_VARIANT,
];
/// The goals scenario with the trocar estimate as the pipeline delivers it: `ihrcc` with the
/// paper's gains and the gain set made for a camera's estimate (docs/controllers.md, "The vision
/// loop").
const GOALS_VISION: &[Variant] = &[paper("ihrcc"), SECS_VISION_VARIANT];
/// … and the gain sets at 002's orientation stiffness, which diverge there (the finding that made
/// [`SECS_VISION`]; pinned in control/cli/tests/goals.rs).
const GOALS_VISION_FAILURES: &[Variant] = &[
    paper("ccc"),
    paper("secs"),
    Variant {
        label: SECS_GOALS_LABEL,
        name: "secs",
        gains: SECS_GOALS,
    },
];
const SECS_VISION_VARIANT: Variant = Variant {
    label: SECS_VISION_LABEL,
    name: "secs",
    gains: SECS_VISION,
};

/// Which of the controllers issue's goals a run of `scenarios/goals.toml` meets (accuracy only;
/// the report also requires the run to be stable): RCM RMSE ≤ 1 mm and max ≤ 3 mm, tip RMSE
/// ≤ 1 mm, wall force RMS ≤ 1 N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalsMet {
    /// RCM error RMSE ≤ [`GoalsMet::RCM_RMSE_M`].
    pub rcm_rmse: bool,
    /// RCM error max ≤ [`GoalsMet::RCM_MAX_M`].
    pub rcm_max: bool,
    /// Tip error RMSE ≤ [`GoalsMet::TIP_RMSE_M`].
    pub tip_rmse: bool,
    /// Wall force RMS ≤ [`GoalsMet::FORCE_RMS_N`].
    pub force_rms: bool,
}

impl GoalsMet {
    /// RCM RMSE goal (m).
    pub const RCM_RMSE_M: f64 = 1e-3;
    /// RCM max goal (m).
    pub const RCM_MAX_M: f64 = 3e-3;
    /// Tip RMSE goal (m).
    pub const TIP_RMSE_M: f64 = 1e-3;
    /// Wall force RMS goal (N).
    pub const FORCE_RMS_N: f64 = 1.0;

    /// The goals `m` meets.
    pub fn of(m: &Metrics) -> Self {
        Self {
            rcm_rmse: m.rcm_error_m.rmse <= Self::RCM_RMSE_M,
            rcm_max: m.rcm_error_m.max <= Self::RCM_MAX_M,
            tip_rmse: m.tip_error_m.rmse <= Self::TIP_RMSE_M,
            force_rms: m.wall_force_n.rmse <= Self::FORCE_RMS_N,
        }
    }

    /// Every goal met.
    pub fn all(&self) -> bool {
        self.rcm_rmse && self.rcm_max && self.tip_rmse && self.force_rms
    }
}

/// Label of [`SECS_GOALS`] in docs/results.md.
pub const SECS_GOALS_LABEL: &str = "secs (fast adaptation)";

/// The gain set that meets `scenarios/goals.toml`: `secs` with 002 Table I's K_x, D_x, P and the
/// derived M_Θ, and two changes (docs/controllers.md, "The goals: SECS with a faster
/// compensator"): the fuzzy rates γ 6.7× (position) and 10× (orientation) the paper's, so the
/// compensator's integral time constant is ≈ 0.45 s / 0.3 s instead of ≈ 3 s and it follows the
/// drive friction and the gravity error along the path; and a stiffer swivel spring that starts
/// softly (k_ψ 300, d_ψ 20, ρ 0.2, onset 0.2: 30 N at the band's edge against Table I's 9 N) so
/// the 20 N nurse does not push ψ out of the band, and reaching the spring does not kick the
/// tip ("Swivel onset"). Stable in the hardware envelope
/// with 2× margin on γ (control/cli/tests/goals.rs) — but, like every `ccc`/`secs` gain set, not
/// with a vision-like trocar estimate (30 Hz, 35 ms late): a known failure pinned there.
pub const SECS_GOALS: &str = "fuzzy.rate = [2.0, 2.0, 2.0, 0.3, 0.3, 0.3]\nswivel.k_psi = 300.0\nswivel.d_psi = 20.0\nswivel.rho = 0.2\nswivel.onset = 0.2\n";

/// Label of [`SECS_VISION`] in docs/results.md.
pub const SECS_VISION_LABEL: &str = "secs (vision loop)";

/// `secs` for a trocar estimate that comes from a camera (30 frames/s, 35 ms late) and is
/// predicted to the tick, as in the pipeline: [`SECS_GOALS`] with the tilt stiffness lowered 12×
/// (K_x rows 4–6: 300 → 25 Nm/rad, ≈ 2 500 N/m at a trocar 10 cm up the shaft, about the wall's
/// contact stiffness instead of 15× it) so the shaft no longer drags the trocar it chases with the
/// estimate's delay; the orientation fuzzy rate 0.3 → 0.1 (its integral re-stiffens the aim);
/// D_x's rotation rows 3.5 → 5 Nm·s/rad; the same swivel spring; and the tool roll, which R_d leaves free, damped for its
/// own inertia (0.06 Nm·s/rad) instead of by D_x, which made joint 7 oscillate at the control rate
/// behind the FRI round trip (docs/controllers.md, "The vision loop"). Stable with the estimate
/// on the goals scenario in and out of the hardware envelope, and on a demo-like world with 60 ms
/// of latency in the envelope (control/cli/tests/goals.rs); the price, on the true trocar: RCM
/// ≈ 0.95 mm RMS and 1.9 N of wall force on the goals scenario (K_x = 300 Nm/rad meets them
/// there, and diverges on the estimate). The pipeline demo's set (scenarios/pipeline.toml).
pub const SECS_VISION: &str = "stiffness = [3000.0, 3000.0, 3000.0, 25.0, 25.0, 25.0]\ndamping = [30.0, 30.0, 30.0, 5.0, 5.0, 5.0]\nroll_damping = 0.06\nfuzzy.rate = [2.0, 2.0, 2.0, 0.1, 0.1, 0.1]\nswivel.k_psi = 300.0\nswivel.d_psi = 20.0\nswivel.rho = 0.2\nswivel.onset = 0.2\n";

/// 000 Table I, on the paper's 5 Hz RCM motion.
const CLAIM_000_TABLE_I: Claim = Claim {
    paper_says: "000 Table I: the neural compensator lowers the trajectory RMSE (line 6.4×, sine 2.4×, helix 1.6×) and the RCM RMSE (1.13×, 1.09×, 1.06×) against the null network.",
    pairs: &[
        ("neural-admittance", "decoupled"),
        ("neural-admittance (wrist RBF)", "decoupled"),
    ],
    verdict: "Trajectory: reproduces, weaker (tip RMSE ≤ 0.95 × on the line, ≤ 0.9 × on the helix, only \"not worse\" on the sine, 5 seeds; `claims_000.rs`): the network, a function of the tip's state learning in ≈ 0.5 s, can remove only the slow part of the shaft's disturbance, not the 5 Hz trocar's: after its 0.5 s moving mean 0.57 (line) and 0.75 (sine) of the baseline's tip RMS is left, above Table I's 0.16 and 0.42, so those sizes cannot show; on the helix (floor 0.47, paper 0.63, ours 0.83) the shortfall is not explained (docs/controllers.md, \"Why the 5 Hz paths gain less than Table I\"). RCM: **does not reproduce**, and no network on the tip reference can show it on this plant: `decoupled` with the tip stiffness doubled tracks the tip 1.9–2.1× better than the baseline and its RCM RMSE is 3–24 % *higher* (5 seeds, every 000 path), where 000 claims 6–13 % lower (ablation `a_more_accurate_tip_buys_no_rcm_accuracy_on_any_000_experiment`). Holding the tip closer to its path pulls the shaft harder against the trocar. The wrist network (not in 000) acts on the RCM error directly; on the 5 Hz paths it lowers it only on the line and raises it on the sine and the helix (docs/controllers.md, \"Neural admittance and decoupled\").",
};
/// 000's paths under realistic breathing (the paper has no such rows).
const CLAIM_000_BREATHING: Claim = Claim {
    paper_says: "000's claim carried to realistic breathing (10 mm, 4 s; not in the paper): the neural compensator lowers the trajectory RMSE, and the RCM RMSE.",
    pairs: &[
        ("neural-admittance", "decoupled"),
        ("neural-admittance (wrist RBF)", "decoupled"),
    ],
    verdict: "Trajectory: reproduces, tip RMSE ≤ 0.7 × the baseline's on every path and seed (`claims_000.rs`). RCM: does not reproduce, for the reason of the Table I rows (the tip-stiffness ablation covers these paths too).",
};
/// 001 Fig. 10.
const CLAIM_001_PUSH: Claim = Claim {
    paper_says: "001 Fig. 10: with a nurse guiding the elbow, IHRCC constrains the swivel angle to the safe area while DCAC does not, and the tip error, d and ‖F_e‖ converge to a smaller area.",
    pairs: &[
        ("ihrcc", "dcac"),
        ("ihrcc (no compensator)", "dcac"),
        (IHRCC_FAST_RCM_LABEL, "dcac"),
    ],
    verdict: "Reproduces (5 seeds, `claims_001.rs`): DCAC ≥ 3 s outside the band, IHRCC ≤ 0.05 s; tip RMSE ≤ 0.6 ×, RCM RMSE and ‖F_e‖ RMS ≤ 0.8 × DCAC's. The swivel term alone keeps the band; the compensators halve the tip error again.",
};
/// 001 Fig. 11.
const CLAIM_001_TELEOP: Claim = Claim {
    paper_says: "001 Fig. 11: on three teleoperated tracking tasks IHRCC improves the tip accuracy, and d and ‖F_e‖ stay in a smaller range than DCAC's.",
    pairs: &[("ihrcc", "dcac"), (IHRCC_FAST_RCM_LABEL, "dcac")],
    verdict: "Tip: reproduces with Table I's gains (tip RMSE ≤ 0.9 × DCAC's, 5 seeds). d and ‖F_e‖: with Table I's rate γ = 0.03 on the RCM rows they are within 0–3 % of DCAC's. That compensator adapts in ≈ 8 s, while DCAC's wall force reverses along the path within 1–3 s: its mean over a run is 0.9–1.3 N of 6.4–6.8 N RMS, so a compensator that slow can remove at most 1–2 % of it. At 100× the rate (`ihrcc (fast RCM adaptation)`) d and ‖F_e‖ RMS fall to 0.16–0.37 × DCAC's (≤ 0.5 × asserted, 5 seeds), the tip to 0.60–0.80 ×, stable in the hardware envelope: **the claim reproduces at that rate** (`claims_001.rs`, docs/controllers.md \"IHRCC and DCAC\").",
};
/// 002 Fig. 7.
const CLAIM_002_FIXED: Claim = Claim {
    paper_says: "002 Fig. 7: under a hand on the elbow at a fixed pose, SECS keeps the swivel angle in the safe band where CCC does not, and the tip and RCM errors converge.",
    pairs: &[("secs", "ccc")],
    verdict: "Reproduces (5 seeds, `controller_claims.rs`): CCC ≥ 5 s outside the band, SECS ≤ 0.05 s; tip RMSE ≤ 0.85 × and RCM RMSE ≤ 0.75 × CCC's.",
};
/// 002 Fig. 8.
const CLAIM_002_TASKS: Claim = Claim {
    paper_says: "002 Fig. 8: on three teleoperated tasks with a hand on the arm, SECS constrains the swivel angle, its errors stay bounded and stable, and its tip accuracy improves on CCC's.",
    pairs: &[("secs", "ccc")],
    verdict: "Reproduces (5 seeds, `controller_claims.rs`): SECS within 0.02 rad of the band (CCC ≥ 2 s outside), tip RMSE ≤ 0.95 × and RCM RMSE ≤ CCC's.",
};

/// The experiments, in report order.
pub const EXPERIMENTS: &[Experiment] = &[
    Experiment {
        id: "000_line",
        paper: "000",
        title: "Table I, straight line, moving RCM (0.05 m at 5 Hz, compliant trocar)",
        scenario: "000_line.toml",
        controllers: NEURAL,
        paper_numbers: Some(TABLE_I_LINE),
        claim: Some(&CLAIM_000_TABLE_I),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "000_sine",
        paper: "000",
        title: "Table I, sine (4× slower), moving RCM (0.05 m at 5 Hz, compliant trocar)",
        scenario: "000_sine.toml",
        controllers: NEURAL,
        paper_numbers: Some(TABLE_I_SINE),
        claim: Some(&CLAIM_000_TABLE_I),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "000_helix",
        paper: "000",
        title: "Table I, helix (10× slower), moving RCM (0.05 m at 5 Hz, compliant trocar)",
        scenario: "000_helix.toml",
        controllers: NEURAL,
        paper_numbers: Some(TABLE_I_HELIX),
        claim: Some(&CLAIM_000_TABLE_I),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "000_line_breathing",
        paper: "000",
        title: "straight line, realistic breathing",
        scenario: "000_line_breathing.toml",
        controllers: NEURAL,
        paper_numbers: None,
        claim: Some(&CLAIM_000_BREATHING),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "000_sine_breathing",
        paper: "000",
        title: "sine, realistic breathing",
        scenario: "000_sine_breathing.toml",
        controllers: NEURAL,
        paper_numbers: None,
        claim: Some(&CLAIM_000_BREATHING),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "000_helix_breathing",
        paper: "000",
        title: "helix, realistic breathing",
        scenario: "000_helix_breathing.toml",
        controllers: NEURAL,
        paper_numbers: None,
        claim: Some(&CLAIM_000_BREATHING),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "001_nurse_push",
        paper: "001",
        title: "Fig. 10, fixed pose, a nurse guides the elbow out (25 N toward ψ = 0.6 rad)",
        scenario: "001_nurse_push.toml",
        controllers: HUMAN_ROBOT,
        paper_numbers: None,
        claim: Some(&CLAIM_001_PUSH),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "001_teleop",
        paper: "001",
        title: "Fig. 11, teleoperated half ellipse (eq. 15, scale 0.5, yaw −90°)",
        scenario: "001_teleop.toml",
        controllers: HUMAN_ROBOT,
        paper_numbers: None,
        claim: Some(&CLAIM_001_TELEOP),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "001_teleop_sine",
        paper: "001",
        title: "Fig. 11, teleoperated sine (eq. 15, scale 0.5)",
        scenario: "001_teleop_sine.toml",
        controllers: HUMAN_ROBOT,
        paper_numbers: None,
        claim: Some(&CLAIM_001_TELEOP),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "001_teleop_triangle",
        paper: "001",
        title: "Fig. 11, teleoperated triangle (eq. 15, scale 0.5)",
        scenario: "001_teleop_triangle.toml",
        controllers: HUMAN_ROBOT,
        paper_numbers: None,
        claim: Some(&CLAIM_001_TELEOP),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "002_fixed_pose_hand",
        paper: "002",
        title: "Fig. 7, fixed pose with hand interaction",
        scenario: "002_fixed_pose_hand.toml",
        controllers: SAFETY,
        paper_numbers: None,
        claim: Some(&CLAIM_002_FIXED),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "002_half_ellipse",
        paper: "002",
        title: "Fig. 8 (I), half-ellipse task",
        scenario: "002_half_ellipse.toml",
        controllers: SAFETY,
        paper_numbers: None,
        claim: Some(&CLAIM_002_TASKS),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "002_sine",
        paper: "002",
        title: "Fig. 8 (II), sine task",
        scenario: "002_sine.toml",
        controllers: SAFETY,
        paper_numbers: None,
        claim: Some(&CLAIM_002_TASKS),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "002_triangle",
        paper: "002",
        title: "Fig. 8 (III), triangle task",
        scenario: "002_triangle.toml",
        controllers: SAFETY,
        paper_numbers: None,
        claim: Some(&CLAIM_002_TASKS),
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "goals",
        paper: "goals",
        title: "realistic breathing (10 mm, 0.25 Hz), nurse push and model error",
        scenario: "goals.toml",
        controllers: GOALS,
        paper_numbers: None,
        claim: None,
        known_failures: &[],
        known_failures_why: "",
    },
    Experiment {
        id: "goals_vision",
        paper: "goals",
        title:
            "the goals with the trocar estimate as the pipeline delivers it (30 Hz, 35 ms late, predicted to the tick)",
        scenario: "goals_vision.toml",
        controllers: GOALS_VISION,
        paper_numbers: None,
        claim: None,
        known_failures: GOALS_VISION_FAILURES,
        known_failures_why: "002 eq. 3 aims the tool straight at the late, noisy estimate with 300 Nm/rad, ≈ 15× the wall's contact stiffness at the trocar: the shaft drags the trocar it aims at and the late estimate closes the loop through the wall (docs/controllers.md, \"The vision loop\"; pinned by `with_a_vision_like_trocar_estimate_the_pose_controllers_diverge_and_ihrcc_does_not`). `secs (vision loop)` is the same controller with the tilt stiffness lowered 12×.",
    },
];

/// Every gain set `reproduce` runs, once each, in report order: what its sweep section covers.
pub fn gain_sets() -> Vec<GainSet> {
    let mut sets: Vec<GainSet> = Vec::new();
    for v in EXPERIMENTS.iter().flat_map(|e| e.controllers) {
        if !sets.iter().any(|g| g.label == v.label) {
            sets.push(GainSet {
                label: v.label.to_string(),
                name: v.name.to_string(),
                gains: v.gains.to_string(),
            });
        }
    }
    sets
}

/// Result of one controller on one experiment.
pub struct RunResult {
    pub controller: String,
    pub metrics: Metrics,
    pub folder: PathBuf,
    /// One of the experiment's [`Experiment::known_failures`]: reported apart from the results.
    pub known_failure: bool,
}

/// Run one experiment's controllers, then its known failures; each run's folder goes under
/// `out/<id>/<controller>/`.
pub fn run_experiment(exp: &Experiment, scenarios: &Path, out: &Path, options: &RunOptions) -> Result<Vec<RunResult>> {
    let path = scenarios.join(exp.scenario);
    let scenario = Scenario::from_file(&path).context("scenario")?;
    let controllers = exp.controllers.iter().map(|v| (v, false));
    let known_failures = exp.known_failures.iter().map(|v| (v, true));
    controllers
        .chain(known_failures)
        .map(|(v, known_failure)| {
            let gains: Option<toml::Table> = if v.gains.is_empty() {
                None
            } else {
                Some(v.gains.parse()?)
            };
            let mut controller = registry::build(v.name, gains.as_ref(), scenario.nominal.clone())?;
            let run = run_with_controller(&scenario, controller.as_mut(), options)?;
            let folder = out.join(exp.id).join(v.label.replace(' ', "_").replace(['(', ')'], ""));
            crate::plots::write_run_with_plots(&run, &scenario, &folder)?;
            Ok(RunResult {
                controller: v.label.to_string(),
                metrics: run.metrics,
                folder,
                known_failure,
            })
        })
        .collect()
}

fn mm(x: f64) -> String {
    format!("{:.2}", x * 1e3)
}

/// A robustness sweep for the report: its result and the folder holding `sweep.png`.
pub struct SweepSection<'a> {
    pub report: &'a SweepReport,
    pub folder: &'a Path,
}

fn pct(fraction: f64) -> String {
    format!("{:.2}", fraction * 1e2)
}

/// Why a run is unstable (the sweep's divergence rule), as the report prints it; None if stable.
fn unstable(m: &Metrics) -> Option<String> {
    let why = divergence(m);
    (!why.is_empty()).then(|| why.join(", "))
}

/// The Markdown report; figure links are relative to `report_dir`.
pub fn render(
    results: &[(&Experiment, Vec<RunResult>)],
    sweep: Option<&SweepSection>,
    report_dir: &Path,
    command: &str,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Reproductions of the papers' experiments\n");
    let _ = writeln!(s, "Generated by `{command}` — do not edit by hand. Simulator: `trocar-sim` with its default hardware-faithful plant (Simulator II: elastic joints, rotor inertia, the KRC's torque loop, the FRI command delay; docs/simulator.md §2); controllers with the papers' gains (docs/controllers.md). Errors in mm, forces in N, swivel in rad. RCM error d is measured against the *true* (simulated) trocar.\n");
    let _ = writeln!(s, "Stability, per run (docs/simulator.md §8): **sat %** of control cycles with a joint torque at its limit, **v-lim %** with a joint over its velocity limit, **end stop** cycles past a joint limit, **chatter %** of cycles in which some joint's commanded torque reverses its increment by ≥ 1 Nm twice running. A run is **unstable** when it diverges by the sweep's rule (`trocar_sim::sweep::divergence`: tip error max > 25 mm, wall force max > 30 N, any end stop, saturation in > 1 % of cycles, or a non-finite state); its accuracy does not count.\n");
    for (exp, runs) in results {
        let _ = writeln!(s, "## {} — {}\n", exp.paper, exp.title);
        let _ = writeln!(s, "Scenario `scenarios/{}`.\n", exp.scenario);
        let (results_rows, failures): (Vec<&RunResult>, Vec<&RunResult>) = runs.iter().partition(|r| !r.known_failure);
        render_table(&mut s, &results_rows);
        if let Some(claim) = exp.claim {
            render_claim(&mut s, claim, exp.paper_numbers, &results_rows);
        }
        if !failures.is_empty() {
            let _ = writeln!(s, "\n**Known failures, not results** — {}\n", exp.known_failures_why);
            render_table(&mut s, &failures);
        }
        if exp.paper == "goals" {
            let _ = writeln!(
                s,
                "\nGoals (controllers issue): RCM RMSE ≤ 1 mm and max ≤ 3 mm, tip RMSE ≤ 1 mm, ‖F_e‖ RMS ≤ 1 N; an unstable run meets none.\n"
            );
            for r in &results_rows {
                let m = &r.metrics;
                let why = unstable(m);
                let met = GoalsMet::of(m);
                let ok = |b: bool| match (&why, b) {
                    (Some(_), _) => "**not met (unstable)**",
                    (None, true) => "met",
                    (None, false) => "**not met**",
                };
                let _ = writeln!(
                    s,
                    "- `{}`: RCM RMSE {}, RCM max {}, tip RMSE {}, force RMS {}{}",
                    r.controller,
                    ok(met.rcm_rmse),
                    ok(met.rcm_max),
                    ok(met.tip_rmse),
                    ok(met.force_rms),
                    why.map_or(String::new(), |w| format!(" — unstable: {w}"))
                );
            }
        }
        if let Some(p) = exp.paper_numbers {
            let _ = writeln!(s, "\nPaper (000 Table I, units as printed; the table mixes scales: RMSE and max differ by ~50×): trajectory RMSE {} → {}, max {} → {}; RCM RMSE {} → {}, max {} → {} (Null → Neural).", p.trajectory_rmse.0, p.trajectory_rmse.1, p.trajectory_max.0, p.trajectory_max.1, p.rcm_rmse.0, p.rcm_rmse.1, p.rcm_max.0, p.rcm_max.1);
        }
        let _ = writeln!(s);
        for r in runs {
            let rel = pathdiff(&r.folder, report_dir);
            let _ = writeln!(
                s,
                "`{}`: ![errors]({rel}/errors.png) ![swivel]({rel}/swivel.png)\n",
                r.controller
            );
        }
    }
    if let Some(sweep) = sweep {
        render_sweep(&mut s, sweep, report_dir, command);
    }
    s
}

/// One results table: accuracy and stability per run.
fn render_table(s: &mut String, runs: &[&RunResult]) {
    let _ = writeln!(s, "| controller | tip RMSE | tip p95 | tip max | RCM RMSE | RCM p95 | RCM max | ‖F_e‖ RMS | ‖F_e‖ max | ψ min | ψ max | s outside band | sat % | v-lim % | end stop | chatter % | stability |");
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in runs {
        let m = &r.metrics;
        let stability = unstable(m).map_or("stable".to_string(), |why| format!("**unstable** ({why})"));
        let _ = writeln!(
        s,
        "| `{}` | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.2} | {} | {} | {} | {} | {stability} |",
        r.controller,
        mm(m.tip_error_m.rmse),
        mm(m.tip_error_m.p95),
        mm(m.tip_error_m.max),
        mm(m.rcm_error_m.rmse),
        mm(m.rcm_error_m.p95),
        mm(m.rcm_error_m.max),
        m.wall_force_n.rmse,
        m.wall_force_n.max,
        m.swivel_rad.min,
        m.swivel_rad.max,
        m.swivel_rad.time_outside_band_s,
        pct(m.fraction(m.event_cycles("torque_saturation"))),
        pct(m.fraction(m.event_cycles("joint_velocity_limit"))),
        m.event_cycles("joint_end_stop"),
        pct(m.fraction(m.torque.chatter_cycles)),
        );
    }
}

/// proposed / baseline, or "—" when the baseline is zero.
fn ratio(proposed: f64, baseline: f64) -> String {
    if baseline > 0.0 {
        format!("{:.2}", proposed / baseline)
    } else {
        "—".to_string()
    }
}

/// The paper's claim, our ratios for each (proposed, baseline) pair, and the verdict.
fn render_claim(s: &mut String, claim: &Claim, paper: Option<PaperRow>, runs: &[&RunResult]) {
    let _ = writeln!(s, "\n**Claim.** {}\n", claim.paper_says);
    if let Some(p) = paper {
        let _ = writeln!(
            s,
            "- paper, Neural / Null: trajectory RMSE × {:.2}, RCM RMSE × {:.2}",
            p.trajectory_rmse.1 / p.trajectory_rmse.0,
            p.rcm_rmse.1 / p.rcm_rmse.0
        );
    }
    let find = |label: &str| runs.iter().find(|r| r.controller == label).map(|r| &r.metrics);
    for (proposed, baseline) in claim.pairs {
        let (Some(a), Some(b)) = (find(proposed), find(baseline)) else {
            continue;
        };
        let _ = writeln!(
            s,
            "- ours, `{proposed}` / `{baseline}`: tip RMSE × {}, RCM RMSE × {}, ‖F_e‖ RMS × {}; s outside band {:.2} vs {:.2}",
            ratio(a.tip_error_m.rmse, b.tip_error_m.rmse),
            ratio(a.rcm_error_m.rmse, b.rcm_error_m.rmse),
            ratio(a.wall_force_n.rmse, b.wall_force_n.rmse),
            a.swivel_rad.time_outside_band_s,
            b.swivel_rad.time_outside_band_s,
        );
    }
    let _ = writeln!(s, "\n{}", claim.verdict);
}

/// `p50 / p95 / max` of a distribution, scaled.
fn dist(d: &Distribution, scale: f64) -> String {
    format!("{:.1} / {:.1} / {:.1}", d.p50 * scale, d.p95 * scale, d.max * scale)
}

fn render_sweep(s: &mut String, sweep: &SweepSection, report_dir: &Path, command: &str) {
    let r = sweep.report;
    let _ = writeln!(
        s,
        "## Robustness sweep — every gain set of `reproduce` in {} randomised situations\n",
        r.runs
    );
    let _ = writeln!(s, "Command: `{command}` (seed {}, base scenario `scenarios/{}`; the rows with a controller's default gains are also `trocar-control sweep --controllers <name> --runs {} --seed {}`). Each situation is 8 s drawn from the ranges of docs/simulator.md §9: start pose, task path and scale, breathing, payload and link-mass errors, a nurse push, 0–2 cycles of extra command delay, the hardware envelope in 25 % of them; every gain set runs in the same situations. Per run the maximum of the tip error, RCM error and wall force, the time outside the swivel band and the chatter (% of cycles); the table gives their p50 / p95 / max over the runs (nearest rank). **Divergent** by the rule above, with the count per reason (a run may have several). Data: `{}`.\n", r.seed, r.base_scenario, r.runs, r.seed, pathdiff(&sweep.folder.join("sweep.json"), report_dir));
    let _ = writeln!(s, "| gain set | runs | divergent | tip error / wall force / end stop / saturation / non-finite | tip error max (mm) | RCM error max (mm) | ‖F_e‖ max (N) | s outside band | chatter % |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for c in &r.controllers {
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} / {} / {} / {} / {} | {} | {} | {} | {} | {} |",
            c.controller,
            c.runs,
            if c.divergent > 0 {
                format!("**{}**", c.divergent)
            } else {
                "0".to_string()
            },
            c.divergent_tip_error,
            c.divergent_wall_force,
            c.divergent_end_stop,
            c.divergent_torque_saturation,
            c.divergent_non_finite,
            dist(&c.tip_error_max_m, 1e3),
            dist(&c.rcm_error_max_m, 1e3),
            dist(&c.wall_force_max_n, 1.0),
            dist(&c.swivel_outside_band_s, 1.0),
            dist(&c.chatter_fraction, 1e2),
        );
    }
    let rel = pathdiff(sweep.folder, report_dir);
    let _ = writeln!(s, "\n![sweep distributions]({rel}/sweep.png)\n");
}

/// `path` relative to `base` when it lies below it, else as given.
fn pathdiff(path: &Path, base: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_controllers::interface::{Joints, SwivelBand};
    use trocar_sim::metrics::{EventLimits, Recorder};

    /// A 1000-cycle run that meets every goal (0.5 mm, 0.5 N) with the given event counts.
    fn run(label: &str, saturation: u64, end_stop: u64, chatter: u64) -> RunResult {
        let limits = EventLimits {
            tip_error_m: 0.02,
            rcm_error_m: 0.01,
            wall_force_n: 10.0,
            velocity: Joints::repeat(2.0),
        };
        let band = SwivelBand { min: -0.3, max: 0.3 };
        let mut m = Recorder::new(limits, band, 1e-3, 0, 0).finish("goals", label, 0, 1e3, 5e3);
        m.cycles = 1000;
        for s in [&mut m.tip_error_m, &mut m.rcm_error_m] {
            (s.rmse, s.max) = (0.5e-3, 0.5e-3);
        }
        (m.wall_force_n.rmse, m.wall_force_n.max) = (0.5, 0.5);
        for e in &mut m.safety_events {
            match e.name {
                "torque_saturation" => e.cycles = saturation,
                "joint_end_stop" => e.cycles = end_stop,
                _ => {}
            }
        }
        m.torque.chatter_cycles = chatter;
        RunResult {
            controller: label.to_string(),
            metrics: m,
            folder: PathBuf::from(label),
            known_failure: false,
        }
    }

    fn line<'a>(text: &'a str, start: &str) -> &'a str {
        text.lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no line {start:?} in\n{text}"))
    }

    #[test]
    fn a_divergent_run_is_marked_unstable_and_meets_no_goal() {
        let goals = EXPERIMENTS.iter().find(|e| e.id == "goals").unwrap();
        let runs = vec![
            // 0.5 % saturation and some chatter: reported, but within the divergence rule.
            run("calm", 5, 0, 40),
            run("stop", 0, 3, 0),
            run("saturating", 20, 0, 0),
        ];
        let text = render(&[(goals, runs)], None, Path::new(""), "cmd");
        let calm = line(&text, "| `calm` |");
        assert!(calm.ends_with("| 0.50 | 0.00 | 0 | 4.00 | stable |"), "{calm}");
        assert!(line(&text, "| `stop` |").ends_with("| 0.00 | 0.00 | 3 | 0.00 | **unstable** (end_stop) |"));
        assert!(
            line(&text, "| `saturating` |").ends_with("| 2.00 | 0.00 | 0 | 0.00 | **unstable** (torque_saturation) |")
        );
        assert_eq!(
            line(&text, "- `calm`"),
            "- `calm`: RCM RMSE met, RCM max met, tip RMSE met, force RMS met"
        );
        let stop = line(&text, "- `stop`");
        assert_eq!(stop.matches("**not met (unstable)**").count(), 4, "{stop}");
        assert!(stop.ends_with(" — unstable: end_stop"), "{stop}");
        assert!(!text.contains("## Robustness sweep"));
    }

    #[test]
    fn known_failures_are_reported_apart_and_claims_print_their_ratios() {
        let vision = EXPERIMENTS.iter().find(|e| e.id == "goals_vision").unwrap();
        let mut diverging = run("secs", 50, 7, 0);
        diverging.known_failure = true;
        let text = render(
            &[(vision, vec![run(SECS_VISION_LABEL, 0, 0, 0), diverging])],
            None,
            Path::new(""),
            "cmd",
        );
        let (results, failures) = text
            .split_once("**Known failures, not results**")
            .expect("a known-failures table");
        assert!(results.contains(&format!("| `{SECS_VISION_LABEL}` |")), "{results}");
        assert!(
            !results.contains("| `secs` |"),
            "a known failure in the results table:\n{results}"
        );
        assert!(
            failures.contains("| `secs` |") && failures.contains("**unstable**"),
            "{failures}"
        );
        // The goals lines judge the results only.
        assert!(!text.contains("- `secs`:"), "{text}");

        let teleop = EXPERIMENTS.iter().find(|e| e.id == "001_teleop").unwrap();
        let mut dcac = run("dcac", 0, 0, 0);
        dcac.metrics.tip_error_m.rmse = 2e-3;
        dcac.metrics.wall_force_n.rmse = 2.0;
        let text = render(
            &[(teleop, vec![dcac, run("ihrcc", 0, 0, 0)])],
            None,
            Path::new(""),
            "cmd",
        );
        assert_eq!(
            line(&text, "- ours, `ihrcc` / `dcac`:"),
            "- ours, `ihrcc` / `dcac`: tip RMSE × 0.25, RCM RMSE × 1.00, ‖F_e‖ RMS × 0.25; s outside band 0.00 vs 0.00"
        );
        assert!(text.contains("**Claim.** 001 Fig. 11"), "{text}");
        // A pair whose run is missing is left out, not printed with made-up numbers.
        assert!(!text.contains(&format!("`{IHRCC_FAST_RCM_LABEL}` / `dcac`")));
    }
}

//! Scenario files: every shipped scenario loads; each bad field in turn is refused with an error
//! that names the field.

use std::path::{Path, PathBuf};
use trocar_sim::{build_controller, Scenario};

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

/// The demo scenario with the plain joint hold, whose gains the bad-field cases below edit.
fn demo() -> String {
    let text = std::fs::read_to_string(scenarios_dir().join("demo.toml")).unwrap();
    let i = text.find("[controller]").expect("demo has a [controller] table");
    format!("{}[controller]\nname = \"joint-pd-gravity\"\n", &text[..i])
}

/// Load `text`, expecting an error naming `field`.
fn refused(text: &str, field: &str) -> String {
    let e = match Scenario::from_toml_str(text, Path::new(".")).and_then(|s| build_controller(&s).map(|_| ())) {
        Ok(()) => panic!("accepted a scenario with a bad {field}"),
        Err(e) => e,
    };
    assert_eq!(e.field, field, "error names the wrong field: {e}");
    assert!(e.to_string().starts_with(&format!("{field}: ")), "{e}");
    e.to_string()
}

#[test]
fn every_shipped_scenario_loads_and_names_a_known_controller() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(scenarios_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            build_controller(&s).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            names.push(s.spec.name.clone());
        }
    }
    for required in [
        "000_line",
        "000_sine",
        "000_helix",
        "000_line_breathing",
        "000_sine_breathing",
        "000_helix_breathing",
        "001_nurse_push",
        "001_teleop",
        "002_fixed_pose_hand",
        "002_half_ellipse",
        "002_sine",
        "002_triangle",
        "demo",
    ] {
        assert!(names.iter().any(|n| n == required), "scenarios/{required}.toml missing");
    }
}

#[test]
fn the_trocar_is_on_the_shaft_at_t0_and_the_tip_inside() {
    let s = Scenario::from_toml_str(&demo(), Path::new(".")).unwrap();
    let mut world = trocar_sim::World::new(&s).unwrap();
    world.observe();
    let t = world.truth;
    assert!(t.rcm_error < 1e-12, "trocar off the shaft by {}", t.rcm_error);
    let depth = (t.trocar - t.tip).norm();
    assert!((0.08..=0.12).contains(&depth), "tip {depth} m below the trocar");
    assert!(t.trocar.z > t.tip.z + 0.05, "tip not below the trocar");
}

#[test]
fn each_bad_field_is_refused_with_its_name() {
    let d = demo();
    let set = |section: &str, line: &str| d.replace(&format!("[{section}]\n"), &format!("[{section}]\n{line}\n"));
    let cases: Vec<(String, &str)> = vec![
        (d.replace("name = \"demo\"", "name = \"\""), "name"),
        (d.replace("duration_s = 10.0", "duration_s = -1.0"), "duration_s"),
        (d.replace("control_hz = 1000.0", "control_hz = 0.0"), "rates.control_hz"),
        (
            d.replace("physics_hz = 5000.0", "physics_hz = 4500.0"),
            "rates.physics_hz",
        ),
        (d.replace("log_hz = 200.0", "log_hz = 300.0"), "rates.log_hz"),
        (d.replace("q0 = [-1.13,", "q0 = [-3.5,"), "robot.q0[0]"),
        (
            d.replace("friction_scale = 1.0", "friction_scale = 2.0"),
            "robot.friction_scale",
        ),
        (
            d.replace("friction_scale = 1.0", "friction_scale = -0.1"),
            "robot.friction_scale",
        ),
        (d.replace("payload_kg = 0.1", "payload_kg = -0.1"), "robot.payload_kg"),
        (format!("{d}\n[drive]\ntorque_gain = -1.0\n"), "drive.torque_gain"),
        (
            format!("{d}\n[drive]\nstiffness_nm_rad = [1e4, 1e4, 0.0, 1e4, 1e4, 1e3, 1e3]\n"),
            "drive.stiffness_nm_rad[2]",
        ),
        (format!("{d}\n[drive]\ndamping_ratio = -0.1\n"), "drive.damping_ratio"),
        (
            format!("{d}\n[drive]\nrotor_inertia_kg_m2 = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0]\n"),
            "drive.rotor_inertia_kg_m2[6]",
        ),
        (
            format!("{d}\n[krc]\ncommand_delay_cycles = 9\n"),
            "krc.command_delay_cycles",
        ),
        (format!("{d}\n[krc]\ntorque_bias_nm = -0.1\n"), "krc.torque_bias_nm"),
        (
            set("robot", "mass_scale = [1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]"),
            "robot.mass_scale[2]",
        ),
        (
            set("robot", "coulomb_velocity_rad_s = 0.0"),
            "robot.coulomb_velocity_rad_s",
        ),
        (set("robot", "flange = \"nowhere\""), "robot.flange"),
        (set("robot", "urdf = \"missing.urdf\""), "robot.urdf"),
        (
            d.replace("[trocar]\n", "[krc]\ntorque_noise_nm = -1.0\n\n[trocar]\n"),
            "krc.torque_noise_nm",
        ),
        (
            d.replace("insertion_depth_m = 0.10", "insertion_depth_m = 0.3"),
            "trocar.insertion_depth_m",
        ),
        (
            d.replace(
                "insertion_depth_m = 0.10",
                "insertion_depth_m = 0.10\nestimate_delay_ms = 250.0",
            ),
            "trocar.estimate_delay_ms",
        ),
        (
            d.replace(
                "insertion_depth_m = 0.10",
                "insertion_depth_m = 0.10\nestimate_delay_ms = nan",
            ),
            "trocar.estimate_delay_ms",
        ),
        (
            d.replace(
                "insertion_depth_m = 0.10",
                "insertion_depth_m = 0.10\nestimate_rate_hz = -30.0",
            ),
            "trocar.estimate_rate_hz",
        ),
        (
            d.replace("[trocar]\n", "[wall]\ntrocar_mass_kg = 0.0\n\n[trocar]\n"),
            "wall.trocar_mass_kg",
        ),
        (
            d.replace("[trocar]\n", "[wall]\ncontact_stiffness_n_m = -5.0\n\n[trocar]\n"),
            "wall.contact_stiffness_n_m",
        ),
        (
            d.replace("amplitude_m = 0.010", "amplitude_m = -0.010"),
            "breathing.amplitude_m",
        ),
        (d.replace("period_s = 4.0", "period_s = 0.0"), "breathing.period_s"),
        (
            d.replace("profile = \"lujan\"", "profile = \"panting\""),
            "breathing.profile",
        ),
        (
            d.replace("axis = [0.0, 0.0, 1.0]", "axis = [0.0, 0.0, 0.0]"),
            "breathing.axis",
        ),
        (set("breathing", "exponent = 9"), "breathing.exponent"),
        (
            d.replace("profile = \"lujan\"", "profile = \"waveform\""),
            "breathing.waveform",
        ),
        (
            d.replace(
                "profile = \"lujan\"",
                "profile = \"waveform\"\nwaveform = { period_cv = 0.9 }",
            ),
            "breathing.waveform.period_cv",
        ),
        (d.replace("force_n = 15.0", "force_n = -15.0"), "nurse[0].force_n"),
        (d.replace("ramp_s = 1.0", "ramp_s = 0.0"), "nurse[0].ramp_s"),
        (
            d.replace("direction = \"swivel+\"", "direction = \"sideways\""),
            "nurse[0].direction",
        ),
        (d.replace("path = \"fixed\"", "path = \"spiral\""), "reference.path"),
        (set("reference", "scale = 0.0"), "reference.scale"),
        (
            d.replace("path = \"fixed\"", "path = \"half_ellipse\"\nperiod_s = -2.0"),
            "reference.period_s",
        ),
        (
            d.replace("path = \"fixed\"", "path = \"sine\"\nwaves = 0.0"),
            "reference.waves",
        ),
        (
            d.replace(
                "[controller]",
                "[swivel]\nband_min_rad = 0.5\nband_max_rad = 0.1\n\n[controller]",
            ),
            "swivel.band_max_rad",
        ),
        (
            d.replace("[controller]", "[limits]\nrcm_error_m = 0.0\n\n[controller]"),
            "limits.rcm_error_m",
        ),
        (
            d.replace("name = \"joint-pd-gravity\"", "name = \"magic\""),
            "controller.name",
        ),
        (
            d.replace(
                "name = \"joint-pd-gravity\"",
                "name = \"joint-pd-gravity\"\n[controller.gains]\nkp = [1.0, 2.0]",
            ),
            "controller.gains.kp",
        ),
        (
            d.replace(
                "name = \"joint-pd-gravity\"",
                "name = \"joint-pd-gravity\"\n[controller.gains]\nkd = [20.0, 20.0, 6.0, 6.0, 0.8, 0.3, 50.0]",
            ),
            "controller.gains.kd[6]",
        ),
        (
            d.replace(
                "name = \"joint-pd-gravity\"",
                "name = \"joint-pd-gravity\"\n[controller.gains]\nadd_gravity = true",
            ),
            "controller.gains.add_gravity",
        ),
        (
            d.replace(
                "name = \"joint-pd-gravity\"",
                "name = \"joint-pd-gravity\"\n[controller.gains]\nki = 3.0",
            ),
            "controller.gains.ki",
        ),
    ];
    for (text, field) in &cases {
        refused(text, field);
    }
    // The message states the rule.
    let m = refused(
        &d.replace("amplitude_m = 0.010", "amplitude_m = -0.010"),
        "breathing.amplitude_m",
    );
    assert!(m.contains("must be ≥ 0"), "{m}");
}

#[test]
fn breathing_that_is_not_a_sine_moves_the_trocar_off_the_regular_cycle() {
    let regular = Scenario::from_toml_str(&demo(), Path::new(".")).unwrap();
    let irregular = demo().replace(
        "profile = \"lujan\"",
        "profile = \"waveform\"\nwaveform = { period_s = 4.0, period_cv = 0.2, amplitude_cv = 0.2, seed = 7 }",
    );
    let irregular = Scenario::from_toml_str(&irregular, Path::new(".")).unwrap();
    // Same rest position at t = 0; later breaths differ in period and depth (20 % CV each).
    let travel = |s: &Scenario| {
        (0..4000)
            .map(|k| s.breathing.displacement(k as f64 * 0.01).0)
            .collect::<Vec<f64>>()
    };
    let (a, b) = (travel(&regular), travel(&irregular));
    let largest = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(
        largest > 1e-3,
        "the waveform profile was not used: differs by {largest} m at most"
    );
    assert!(b.iter().all(|x| x.abs() < 0.03), "an excursion beyond 3 cm");
}

#[test]
fn unknown_keys_and_wrong_types_are_refused_by_the_parser_with_the_key() {
    let d = demo();
    let unknown = d.replace("[breathing]\n", "[breathing]\namplitude_mm = 3.0\n");
    let Err(e) = Scenario::from_toml_str(&unknown, Path::new(".")) else {
        panic!("unknown key accepted")
    };
    assert!(e.to_string().contains("amplitude_mm"), "{e}");
    let Err(e) = Scenario::from_toml_str(&d.replace("seed = 1", "seed = \"one\""), Path::new(".")) else {
        panic!("string seed accepted")
    };
    assert!(e.to_string().contains("seed"), "{e}");
}

/// The KRC's own torque-step supervision (axismaxdeltatrq) is a safety event of the run: none
/// for the demo's controller at the KRC's limits, and every step above a limit set below the
/// controller's own steps is counted.
#[test]
fn the_krcs_torque_step_supervision_is_reported_as_a_safety_event() {
    use trocar_sim::{run_scenario, RunOptions};
    let options = RunOptions {
        duration_s: Some(1.0),
        ..RunOptions::default()
    };
    let demo = std::fs::read_to_string(scenarios_dir().join("demo.toml")).unwrap();
    let run = |text: &str| {
        let s = Scenario::from_toml_str(text, &scenarios_dir()).unwrap();
        run_scenario(&s, &options).unwrap().metrics
    };
    let quiet = run(&demo);
    assert_eq!(quiet.event_cycles("krc_torque_step"), 0, "{:?}", quiet.safety_events);
    // 1 µNm per cycle: the controller's smallest corrections step more than that.
    let strict = if demo.contains("[krc]") {
        demo.replacen(
            "[krc]",
            "[krc]\nmax_delta_torque_nm = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6]",
            1,
        )
    } else {
        format!("{demo}\n[krc]\nmax_delta_torque_nm = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6]\n")
    };
    let tight = run(&strict);
    assert!(
        tight.event_cycles("krc_torque_step") > tight.cycles / 2,
        "{} of {} cycles flagged",
        tight.event_cycles("krc_torque_step"),
        tight.cycles
    );
}

//! `trocar-demo`: the whole system on the built-in simulator — `sim-robot` (the LWR4+
//! behind FRI on loopback, in a breathing patient, with a nurse push), the control daemon and the
//! vision service watching a synthetic camera — for about 30 s, then a run folder with a report
//! against the goals (`crate`). `--single-process` runs the older in-process demo.

use crate::{report, PathSpec, Pipeline, PipelineOptions, Programs, TransportChoice};
use anyhow::{bail, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use trocar_sim::{run_scenario, RunOptions, Scenario};

const SINGLE_PROCESS_SCENARIO: &str = include_str!("../../scenarios/demo.toml");

#[derive(Args)]
pub struct DemoArgs {
    /// Run folder (created; an earlier demo run there is replaced): report.md, summary.json,
    /// truth.png, the daemon's run folder, the vision frame strip and video, every config used.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// How vision talks to control: iceoryx2 shared memory, or UDP with HMAC (a fresh key in
    /// the run folder) as if on two machines.
    #[arg(long, value_enum, default_value_t = TransportChoice::Iceoryx2)]
    pub transport: TransportChoice,
    /// Length of the teleoperated run (s).
    #[arg(long, default_value_t = 30.0)]
    pub duration_s: f64,
    /// The AR task path (002's teleoperation tasks, 60 × 30 mm).
    #[arg(long, value_enum, default_value_t = PathSpec::HalfEllipse)]
    pub task: PathSpec,
    /// Teleop controller (default: scenarios/pipeline.toml's `secs` with its gains); any
    /// other name runs with the paper's gains.
    #[arg(long, value_enum)]
    pub controller: Option<trocar_controllers::ControllerName>,
    /// Run the daemon's loop and the simulated KRC with SCHED_FIFO at this priority (1–99;
    /// needs CAP_SYS_NICE or root, warns otherwise): less wake-up jitter on a busy machine.
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub fifo_priority: Option<i32>,
    /// The `trocar-vision` program (default: next to this one).
    #[arg(long)]
    pub vision_bin: Option<PathBuf>,
    /// The in-process simulator demo instead (no vision, no transport): scenarios/demo.toml.
    #[arg(long)]
    pub single_process: bool,
    /// The simulated patient's breathing: the scenario's regular Lujan breath, or one that is
    /// not a sine (the profiles of docs/pipeline.md, "Breathing prediction").
    #[arg(long, value_enum, default_value_t = BreathingChoice::Lujan)]
    pub breathing: BreathingChoice,
    /// With `--transport udp`: vision runs as a second machine — its own network namespace
    /// (a veth pair to the daemon's) and time namespace, its CLOCK_MONOTONIC this many ms ahead
    /// of the daemon's (negative: behind). Needs root and iproute2 (`ip`).
    #[arg(long, allow_negative_numbers = true)]
    pub vision_clock_offset_ms: Option<f64>,
    /// Exit with status 2 when the report's metrics miss a goal.
    #[arg(long)]
    pub require_goals: bool,
    /// Serve the run live to Foxglove: the daemon (arm, tool, trocar, plots) on ADDR, vision
    /// (camera with annotations, trocar estimate) on the next port; without a value
    /// 127.0.0.1:8765 and :8766. The demo prints both addresses to open. Another interface
    /// only if told (`--live 0.0.0.0:8765`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<std::net::SocketAddr>,
}

/// `--breathing`: the profiles of `crate::prediction::profiles`, in that order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BreathingChoice {
    /// Regular Lujan, 10 mm, 4 s (the scenario's own).
    Lujan,
    /// Volume-controlled ventilation, 5 s, I:E 1:2, square flow.
    Ventilated,
    /// Free breathing: period and amplitude CV 15 %, sighs, baseline drift.
    Free,
    /// Free breathing with a period CV of 25 %.
    Irregular,
    /// Lujan with a 10 s breath hold at 40 s of simulated time.
    Hold,
}

/// The pipeline scenario with its `[breathing]` replaced by `choice`'s waveform.
fn scenario_with_breathing(choice: BreathingChoice) -> Result<String> {
    let text = crate::setup::PIPELINE_SCENARIO;
    if choice == BreathingChoice::Lujan {
        return Ok(text.to_string());
    }
    let profile = crate::prediction::profiles()[choice as usize];
    let mut scenario: toml::Table = text.parse()?;
    let breathing = scenario
        .get_mut("breathing")
        .and_then(toml::Value::as_table_mut)
        .ok_or_else(|| anyhow::anyhow!("the pipeline scenario has no [breathing] table"))?;
    breathing.insert("profile".into(), "waveform".into());
    breathing.insert("amplitude_m".into(), profile.amplitude_m.into());
    breathing.insert("waveform".into(), toml::Value::try_from(profile.waveform)?);
    Ok(format!(
        "# scenarios/pipeline.toml with the breathing of `--breathing {choice:?}`: {}\n{}",
        profile.name,
        toml::to_string(&scenario)?
    ))
}

pub fn run(args: DemoArgs) -> Result<()> {
    if args.single_process {
        return run_single_process(&args.out);
    }
    if !(args.duration_s >= 5.0 && args.duration_s <= 3600.0) {
        bail!("--duration-s: must be in [5, 3600] s (got {})", args.duration_s);
    }
    if args.vision_clock_offset_ms.is_some() && args.transport != TransportChoice::Udp {
        bail!("--vision-clock-offset-ms: needs --transport udp (over iceoryx2 vision shares the daemon's host)");
    }
    let hosts = match args.vision_clock_offset_ms {
        Some(ms) if ms.is_finite() && ms.abs() <= 3.6e6 => {
            Some(crate::two_hosts::TwoHosts::create((ms * 1e6).round() as i64)?)
        }
        Some(ms) => bail!("--vision-clock-offset-ms: must be finite and within an hour (got {ms})"),
        None => None,
    };
    let programs = Programs::beside_current_exe(args.vision_bin.clone())?;
    let mut options = PipelineOptions::new(args.out.clone(), args.transport);
    options.duration_s = args.duration_s;
    options.controller = args.controller;
    options.task = args.task;
    options.fifo_priority = args.fifo_priority;
    options.live = args.live;
    options.scenario_toml = scenario_with_breathing(args.breathing)?;
    options.vision_host = hosts.as_ref().map(|h| h.host.clone());
    println!(
        "trocar demo: sim-robot + daemon + vision over {:?}, {:.0} s; run folder {}",
        args.transport,
        args.duration_s,
        args.out.display()
    );
    let pipeline = Pipeline::start(&options, programs)?;
    for (url, what) in pipeline
        .live_urls
        .iter()
        .zip(["the arm, tool and trocar", "the camera and its annotations"])
    {
        println!("  live view ({what}): open Foxglove → Open connection → {url}");
    }
    if !pipeline.live_urls.is_empty() {
        println!("  layout: docs/foxglove-layout.json (Foxglove → Layouts → Import)");
    }
    println!(
        "  all three processes are up; teleop runs for {:.0} s …",
        args.duration_s
    );
    let folder = pipeline.finish()?;
    let s = report::write_report(&folder)?;
    println!(
        "  `{}` over {}, teleop {:.1} s, final mode {}",
        s.controller, s.transport, s.teleop_s, s.final_mode
    );
    let line = goal_line;
    line(
        "RCM error RMSE (true trocar)",
        s.rcm_true_mm.rmse,
        "mm",
        report::GOAL_RCM_RMSE_MM,
    );
    line(
        "RCM error max (true trocar)",
        s.rcm_true_mm.max,
        "mm",
        report::GOAL_RCM_MAX_MM,
    );
    line(
        "tip deviation from the AR path, RMSE",
        s.path_deviation_mm.as_ref().map_or(f64::INFINITY, |p| p.rmse),
        "mm",
        report::GOAL_TIP_RMSE_MM,
    );
    line("wall force RMS", s.wall_force_n.rmse, "N", report::GOAL_FORCE_RMS_N);
    println!(
        "  capture → torque latency p50 {:.1} ms, p99 {:.1} ms",
        s.latency_capture_to_torque_us.p50_us / 1e3,
        s.latency_capture_to_torque_us.p99_us / 1e3
    );
    if let Some(p) = &s.trocar_prediction {
        println!(
            "  trocar used vs true, RMS / p95 / max: {} ({:.0} % of ticks on the model)",
            p.side_by_side_mm(),
            p.model_share * 100.0
        );
    }
    if let Some(p) = &s.trocar_prediction_without_push {
        println!(
            "  … without the nurse's push (the breathing alone): {}",
            p.side_by_side_mm()
        );
    }
    println!("  report: {}", folder.dir.join("report.md").display());
    if args.require_goals && !s.goals_met {
        eprintln!("demo: a goal was not met (see the report)");
        std::process::exit(2);
    }
    Ok(())
}

/// One metric next to its goal.
fn goal_line(what: &str, value: f64, unit: &str, goal: f64) {
    println!(
        "  {what:<38} {value:>7.3} {unit:<3} (goal ≤ {goal} {unit}: {})",
        if value <= goal { "met" } else { "NOT met" }
    );
}

fn run_single_process(out: &Path) -> Result<()> {
    let scenario = Scenario::from_toml_str(SINGLE_PROCESS_SCENARIO, Path::new("."))?;
    let options = RunOptions {
        duration_s: None,
        seed: None,
        progress: trocar_control::plots::ProgressBar::on_terminal(),
    };
    let run = run_scenario(&scenario, &options)?;
    trocar_control::plots::write_run_with_plots(&run, &scenario, out)?;
    let m = &run.metrics;
    println!(
        "trocar demo (single process): {} with `{}` on the simulated LWR4+ ({:.0}× real time)",
        scenario.spec.description,
        m.controller,
        run.realtime_factor()
    );
    let line = goal_line;
    line(
        "RCM error RMSE",
        m.rcm_error_m.rmse * 1e3,
        "mm",
        report::GOAL_RCM_RMSE_MM,
    );
    line("RCM error max", m.rcm_error_m.max * 1e3, "mm", report::GOAL_RCM_MAX_MM);
    line(
        "tip error RMSE",
        m.tip_error_m.rmse * 1e3,
        "mm",
        report::GOAL_TIP_RMSE_MM,
    );
    line("wall force RMS", m.wall_force_n.rmse, "N", report::GOAL_FORCE_RMS_N);
    println!("  run folder: {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;
    use std::collections::BTreeSet;
    use trocar_daemon::channels;
    use trocar_vision::recording as vision;

    /// Every topic the shipped Foxglove layout opens, and every field its plots read.
    fn layout() -> serde_json::Value {
        let text = include_str!("../../docs/foxglove-layout.json");
        serde_json::from_str(text).expect("docs/foxglove-layout.json is JSON")
    }

    #[test]
    fn the_foxglove_layout_names_only_topics_and_fields_the_recordings_write() {
        let written: BTreeSet<&str> = [
            channels::TF,
            channels::ROBOT_DESCRIPTION,
            channels::JOINT_STATES,
            channels::TIP,
            channels::TIP_DESIRED,
            channels::TROCAR,
            channels::RCM,
            channels::SCENE,
            channels::ERRORS,
            channels::LOG,
            vision::IMAGE,
            vision::CALIBRATION,
            vision::ANNOTATIONS,
            vision::TROCAR,
            vision::SCENE,
        ]
        .into();
        let panels = layout()["configById"].as_object().unwrap().clone();
        let mut used = BTreeSet::new();
        let mut fields = Vec::new();
        for (id, config) in &panels {
            if let Some(topics) = config["topics"].as_object() {
                used.extend(topics.keys().cloned());
            }
            if let Some(layers) = config["layers"].as_object() {
                used.extend(layers.values().filter_map(|l| l["topic"].as_str()).map(String::from));
            }
            let image = &config["imageMode"];
            for key in ["imageTopic", "calibrationTopic"] {
                used.extend(image[key].as_str().map(String::from));
            }
            if let Some(a) = image["annotations"].as_object() {
                used.extend(a.keys().cloned());
            }
            used.extend(config["topicToRender"].as_str().map(String::from));
            for path in config["paths"].as_array().into_iter().flatten() {
                let value = path["value"].as_str().unwrap();
                let (topic, field) = value
                    .split_once('.')
                    .unwrap_or_else(|| panic!("{id}: plot path {value}"));
                used.insert(topic.to_string());
                fields.push((topic.to_string(), field.to_string()));
            }
        }
        let unknown: Vec<&String> = used.iter().filter(|t| !written.contains(t.as_str())).collect();
        assert!(unknown.is_empty(), "the layout opens topics nobody writes: {unknown:?}");
        assert!(used.contains(vision::IMAGE) && used.contains(channels::ROBOT_DESCRIPTION));
        // The plots read fields of the daemon's typed `/errors` record.
        let schema = serde_json::to_value(schemars::schema_for!(channels::CycleErrors)).unwrap();
        let properties = schema["properties"].as_object().unwrap();
        for (topic, field) in &fields {
            assert_eq!(topic, channels::ERRORS, "plot of {topic}.{field}");
            assert!(properties.contains_key(field), "`/errors` has no field `{field}`");
        }
        assert!(fields.iter().any(|(_, f)| f == "wall_force_estimate_n"));
    }

    #[test]
    fn every_breathing_choice_gives_a_pipeline_scenario_with_that_waveform() {
        for choice in BreathingChoice::value_variants() {
            let text = scenario_with_breathing(*choice).unwrap();
            let scenario = Scenario::from_toml_str(&text, Path::new(".")).unwrap();
            let spec = &scenario.spec.breathing;
            match choice {
                BreathingChoice::Lujan => assert_eq!(spec.profile, "lujan"),
                other => {
                    assert_eq!(spec.profile, "waveform", "{other:?}");
                    let expected = crate::prediction::profiles()[*other as usize].waveform;
                    assert_eq!(spec.waveform, Some(expected), "{other:?}");
                }
            }
        }
    }
}

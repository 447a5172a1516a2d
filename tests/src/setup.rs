//! The pipeline's run folder: every file the three processes read, written before they start,
//! so a run can be inspected and repeated by hand (`daemon.toml`, `vision/vision.toml`,
//! `transport.toml`, `scenario.toml`, and for UDP a fresh pre-shared key `psk.hex`). Vision
//! records `vision/vision.mcap` (camera, annotations, estimates) beside the daemon's `log.mcap`.

use super::rig::{PathSpec, Rig, CAMERA_YAML};
use anyhow::{bail, Context, Result};
use rand::RngCore;
use std::path::{Path, PathBuf};
use trocar_controllers::ControllerName;
use trocar_daemon::config::{Backend, DaemonConfig, OperatorSource, StartMode, TrocarSource};
use trocar_shared::{MessageKind, TransportKind};
use trocar_sim::Scenario;
use trocar_vision::recording::RecordingConfig;

/// The shipped world of the demo (scenarios/pipeline.toml).
pub const PIPELINE_SCENARIO: &str = include_str!("../../scenarios/pipeline.toml");

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportChoice {
    /// Shared memory on this machine.
    Iceoryx2,
    /// HMAC-authenticated UDP on 127.0.0.1, as if vision ran on a second machine.
    Udp,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct PipelineOptions {
    /// Run folder (created; an earlier demo run folder there is replaced).
    pub out: PathBuf,
    pub transport: TransportChoice,
    /// Length of the daemon's run (s).
    pub duration_s: f64,
    /// Teleop controller (None: the scenario's `[controller]`, with its gains).
    pub controller: Option<ControllerName>,
    /// Scenario TOML text (the plant and the trocar); relative paths in it resolve against `.`.
    #[serde(skip)]
    pub scenario_toml: String,
    /// Camera frame rate (fps).
    pub camera_fps: f64,
    /// The AR task path vision publishes and the operator traces.
    pub task: PathSpec,
    /// Seconds per pass along the AR path.
    pub path_period_s: f64,
    /// The simulated KRC switches to command mode after this long (s).
    pub command_after_s: f64,
    /// iceoryx2 service prefix (unique per run so parallel runs do not meet).
    pub iox_prefix: String,
    /// Trocar estimate older than this: FreezeTrocar; older than `trocar_stop_age_ms`: SafeStop.
    pub trocar_max_age_ms: f64,
    pub trocar_stop_age_ms: f64,
    /// SCHED_FIFO priority for the daemon's loop and the simulated KRC (None: normal
    /// scheduling); warned about, not fatal, where not permitted.
    pub fifo_priority: Option<i32>,
    /// UDP only: vision sends (or binds) these message types on these ports instead of the
    /// daemon's (a test's relay in the middle, `tests/pipeline_udp_attacks.rs`; a clock probe
    /// nobody answers, `tests/pipeline_udp_unsynchronised.rs`).
    #[serde(skip)]
    pub vision_ports: Vec<(MessageKind, u16)>,
    /// UDP only: vision on another "host" (`two_hosts`: its own network and time namespaces;
    /// `tests/pipeline_two_clocks.rs`). None: on this one.
    pub vision_host: Option<crate::two_hosts::VisionHost>,
    /// Serve the run live to Foxglove: the daemon on this address, vision on the next port
    /// (port 0: both pick a free port). None: off.
    pub live: Option<std::net::SocketAddr>,
    /// Camera images per second in vision's recording (`vision/vision.mcap`).
    pub vision_image_hz: f64,
}

impl PipelineOptions {
    pub fn new(out: PathBuf, transport: TransportChoice) -> Self {
        PipelineOptions {
            out,
            transport,
            duration_s: 30.0,
            controller: None,
            scenario_toml: PIPELINE_SCENARIO.to_string(),
            camera_fps: 30.0,
            task: PathSpec::HalfEllipse,
            path_period_s: 10.0,
            command_after_s: 2.0,
            iox_prefix: format!("trocar-demo-{}", std::process::id()),
            trocar_max_age_ms: 100.0,
            trocar_stop_age_ms: 500.0,
            vision_ports: Vec::new(),
            vision_host: None,
            fifo_priority: None,
            live: None,
            vision_image_hz: 5.0,
        }
    }
}

/// The written run folder.
#[derive(Clone, Debug)]
pub struct RunFolder {
    pub dir: PathBuf,
    pub options: PipelineOptions,
    pub scenario: PathBuf,
    pub daemon_toml: PathBuf,
    pub daemon_dir: PathBuf,
    pub vision_toml: PathBuf,
    pub transport_toml: PathBuf,
    pub truth_csv: PathBuf,
    pub sim_robot_json: PathBuf,
    pub transport: trocar_shared::Config,
}

/// Marks a folder as a demo run folder (an existing one may be replaced).
const MARKER: &str = "pipeline.json";

impl RunFolder {
    pub fn create(options: &PipelineOptions) -> Result<Self> {
        let dir = options.out.clone();
        if dir.exists() && std::fs::read_dir(&dir)?.next().is_some() {
            if !dir.join(MARKER).is_file() {
                bail!(
                    "{} exists and is not a demo run folder (no {MARKER}): choose another --out",
                    dir.display()
                );
            }
            std::fs::remove_dir_all(&dir).with_context(|| format!("replace {}", dir.display()))?;
        }
        std::fs::create_dir_all(dir.join("vision"))?;
        let dir = dir.canonicalize()?;
        std::fs::write(dir.join(MARKER), serde_json::to_string_pretty(options)?)?;

        let scenario_path = dir.join("scenario.toml");
        std::fs::write(&scenario_path, &options.scenario_toml)?;
        let scenario = Scenario::from_file(&scenario_path).map_err(|e| anyhow::anyhow!("scenario: {e}"))?;

        let transport = transport_config(options, &dir)?;
        let transport_toml = dir.join("transport.toml");
        std::fs::write(&transport_toml, toml::to_string_pretty(&transport)?)?;

        // The world: where the board, camera and path are (rig.rs).
        let tip = scenario.initial_tip();
        let rig = Rig::new(scenario.trocar_position(), tip, 0.5, 15.0);
        let path = options.task;
        let vision_transport = if options.vision_ports.is_empty() && options.vision_host.is_none() {
            transport_toml.clone()
        } else {
            let mut t = transport.clone();
            for (kind, port) in &options.vision_ports {
                t.udp.ports.set(*kind, *port);
            }
            if let Some(h) = &options.vision_host {
                // The mirror image of the daemon's: bind on vision's end, send to the daemon's.
                t.udp.bind_address = h.vision_ip.to_string();
                t.udp.peer_address = h.control_ip.to_string();
            }
            let p = dir.join("vision").join("transport.toml");
            std::fs::write(&p, toml::to_string_pretty(&t)?)?;
            p
        };
        let vision_toml = dir.join("vision").join("vision.toml");
        std::fs::write(dir.join("vision").join("camera.yaml"), CAMERA_YAML)?;
        let mut vision_config = rig.vision_config(
            &path_str(&vision_transport),
            &format!("{}-world", options.iox_prefix),
            options.camera_fps,
            &path,
            (options.duration_s / 6.0).max(0.5),
        );
        vision_config.recording = RecordingConfig {
            mcap: Some("vision.mcap".into()),
            live: options.live.map(|a| match a.port() {
                0 => a,
                p => std::net::SocketAddr::new(a.ip(), p.wrapping_add(1)),
            }),
            image_hz: options.vision_image_hz,
            base_frame: scenario.spec.robot.base.clone(),
            ..Default::default()
        };
        std::fs::write(
            &vision_toml,
            format!(
                "# Written by `trocar-demo` from tests/src/rig.rs: the simulated camera of the pipeline.\n{}",
                toml::to_string(&vision_config)?
            ),
        )?;

        let daemon_dir = dir.join("daemon");
        let daemon = daemon_config(options, &scenario, &scenario_path, &daemon_dir, &transport)?;
        let daemon_toml = dir.join("daemon.toml");
        std::fs::write(&daemon_toml, daemon.to_toml())?;
        Ok(RunFolder {
            truth_csv: dir.join("truth.csv"),
            sim_robot_json: dir.join("sim-robot.json"),
            dir,
            options: options.clone(),
            scenario: scenario_path,
            daemon_toml,
            daemon_dir,
            vision_toml,
            transport_toml,
            transport,
        })
    }

    /// `trocar-control sim-robot …` for a daemon listening on `fri_port`.
    pub fn sim_robot_args(&self, fri_port: u16) -> Vec<String> {
        let o = &self.options;
        let mut args = vec![
            "sim-robot".into(),
            "--scenario".into(),
            path_str(&self.scenario),
            "--remote".into(),
            format!("127.0.0.1:{fri_port}"),
            "--command-after-s".into(),
            o.command_after_s.to_string(),
            // The world the synthetic camera renders: the true trocar, always local iceoryx2.
            "--publish-trocar-hz".into(),
            "500".into(),
            "--iox-prefix".into(),
            format!("{}-world", o.iox_prefix),
            "--truth-csv".into(),
            path_str(&self.truth_csv),
            "--report".into(),
            path_str(&self.sim_robot_json),
        ];
        if let Some(p) = o.fifo_priority {
            args.extend(["--fifo-priority".into(), p.to_string()]);
        }
        args
    }
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}

fn transport_config(options: &PipelineOptions, dir: &Path) -> Result<trocar_shared::Config> {
    let mut t = trocar_shared::Config::default();
    t.iceoryx2.service_prefix = options.iox_prefix.clone();
    if options.transport == TransportChoice::Udp {
        t.transport = TransportKind::Udp;
        // Free ports on loopback, one per message type, outside the ephemeral range (a released
        // bind(0) port can be taken by another socket before our process binds it).
        let ports = trocar_shared::loopback_ports::free_udp_ports(MessageKind::ALL.len())?;
        for (kind, port) in MessageKind::ALL.iter().zip(ports) {
            t.udp.ports.set(*kind, port);
        }
        // A fresh random key per family, each readable by its owner only (refused otherwise):
        // `psk.hex` is the shared `udp.key_file` (vision and telemetry only — the attacks test
        // swaps it for a wrong key or removes it); commands and master state have their own.
        let write_key = |name: &str| -> Result<std::path::PathBuf> {
            let mut key = [0u8; 32];
            rand::rng().fill_bytes(&mut key);
            let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
            let path = dir.join(name);
            std::fs::write(&path, hex + "\n")?;
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
            }
            Ok(path)
        };
        t.udp.key_file = Some(write_key("psk.hex")?);
        if let Some(h) = &options.vision_host {
            // The daemon's side of the veth pair; vision's config mirrors it (above).
            t.udp.bind_address = h.control_ip.to_string();
            t.udp.peer_address = h.vision_ip.to_string();
        }
        t.udp.keys.command = Some(write_key("command.key")?);
        t.udp.keys.master = Some(write_key("master.key")?);
    }
    t.validate().map_err(|e| anyhow::anyhow!("transport: {e}"))?;
    Ok(t)
}

fn daemon_config(
    options: &PipelineOptions,
    scenario: &Scenario,
    scenario_path: &Path,
    run_dir: &Path,
    transport: &trocar_shared::Config,
) -> Result<DaemonConfig> {
    let mut c = DaemonConfig::default();
    c.robot.backend = Backend::Fri;
    c.robot.fri_bind = "127.0.0.1:0".into();
    c.robot.scenario = scenario_path.to_path_buf();
    // A shared 2-core machine stalls processes for up to ~150 ms; a real KRC link would use 10.
    c.robot.comm_timeout_ms = 250.0;
    let spec = &scenario.spec.controller;
    let scenario_controller = ControllerName::parse(&spec.name).context("the pipeline scenario's controller.name")?;
    match options.controller {
        Some(name) if name != scenario_controller => {
            c.controller.name = name;
            c.controller.gains = None;
        }
        _ => {
            c.controller.name = scenario_controller;
            c.controller.gains = (!spec.gains.is_empty()).then(|| spec.gains.clone());
        }
    }
    c.operator.source = OperatorSource::VisionPath;
    c.operator.path_id = 1;
    c.operator.path_period_s = options.path_period_s;
    c.trocar.source = TrocarSource::Transport;
    c.trocar.max_age_ms = options.trocar_max_age_ms;
    c.trocar.stop_age_ms = options.trocar_stop_age_ms;
    c.start.mode = StartMode::Teleop;
    c.rt.fifo_priority = options.fifo_priority;
    c.run.dir = run_dir.to_path_buf();
    c.run.duration_s = Some(options.duration_s);
    c.run.live = options.live;
    c.transport = transport.clone();
    c.validate().map_err(|e| anyhow::anyhow!("daemon config: {e}"))?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_runs_the_vision_loop_secs_of_the_results_on_the_elastic_plant() {
        let scenario = Scenario::from_toml_str(PIPELINE_SCENARIO, Path::new(".")).unwrap();
        let gains: toml::Table = trocar_control::reproduce::SECS_VISION.parse().unwrap();
        assert_eq!(scenario.spec.controller.name, "secs");
        assert_eq!(scenario.spec.controller.gains, gains);
        assert_eq!(scenario.spec.drive.model, trocar_sim::plant::DriveModel::Elastic);
    }
}

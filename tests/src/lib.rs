//! The whole system as separate processes (docs/architecture.md "pipeline"): `sim-robot` (the
//! simulated LWR4+ behind FRI on loopback, and the world the synthetic camera sees), the control
//! daemon, and the vision service, wired over iceoryx2 or authenticated UDP. Used by
//! `trocar-demo` and by the cross-process tests in `tests/`.
//!
//! | file | concept |
//! |---|---|
//! | `process` | a child process: ready line, SIGINT stop, kill on drop |
//! | `rig` | the simulated operating room: board, camera and task path from the scenario |
//! | `setup` | the run folder: every config the three processes read |
//! | `report` | ground truth against the goals, plots, `report.md` |
//! | `two_hosts` | vision on a second "machine": its own network and time namespaces |

pub mod demo;
pub mod harness;
pub mod prediction;
pub mod process;
pub mod report;
pub mod rig;
pub mod setup;
pub mod two_hosts;

use anyhow::{bail, Context, Result};
use process::NodeProcess;
use setup::RunFolder;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use rig::PathSpec;
pub use setup::{PipelineOptions, TransportChoice};

/// Where the two programs are.
#[derive(Clone, Debug)]
pub struct Programs {
    pub control: PathBuf,
    pub vision: PathBuf,
}

impl Programs {
    /// `trocar-control` and `trocar-vision` are expected next to this program (all three are
    /// built into the same `target/<profile>/`), unless `vision` is given.
    pub fn beside_current_exe(vision: Option<PathBuf>) -> Result<Self> {
        let this = std::env::current_exe().context("path of this program")?;
        let control = this.with_file_name("trocar-control");
        let vision = vision.unwrap_or_else(|| this.with_file_name("trocar-vision"));
        for (program, package) in [(&control, "trocar-control"), (&vision, "trocar-vision")] {
            if !program.is_file() {
                bail!(
                    "{} does not exist: build it (`cargo build --release -p {package}`){}",
                    program.display(),
                    if package == "trocar-vision" {
                        " or pass --vision-bin"
                    } else {
                        ""
                    }
                );
            }
        }
        Ok(Programs { control, vision })
    }
}

/// The three running processes.
pub struct Pipeline {
    pub folder: RunFolder,
    pub programs: Programs,
    pub daemon: NodeProcess,
    pub sim_robot: NodeProcess,
    pub vision: Option<NodeProcess>,
    vision_starts: u32,
    /// The live views to open in Foxglove (`ws://…`): the daemon's, then vision's.
    pub live_urls: Vec<String>,
}

const READY_TIMEOUT: Duration = Duration::from_secs(60);

impl Pipeline {
    /// Writes the run folder and starts daemon → sim-robot → vision.
    pub fn start(options: &PipelineOptions, programs: Programs) -> Result<Self> {
        let folder = RunFolder::create(options)?;
        let dir = folder.dir.clone();
        let mut daemon = NodeProcess::spawn(
            "daemon",
            &programs.control,
            &["daemon".into(), "--config".into(), path_arg(&folder.daemon_toml)],
            &dir,
        )?;
        let mut live_urls = Vec::new();
        if options.live.is_some() {
            // Printed before the ready line.
            live_urls.push(live_url(&daemon.wait_for(trocar_recording::LIVE_VIEW, READY_TIMEOUT)?)?);
        }
        let ready = daemon.wait_for("ready fri_port=", READY_TIMEOUT)?;
        let port: u16 = ready
            .split_whitespace()
            .find_map(|w| w.strip_prefix("fri_port="))
            .and_then(|p| p.parse().ok())
            .with_context(|| format!("daemon ready line without a port: {ready}"))?;
        let mut sim_robot = NodeProcess::spawn("sim-robot", &programs.control, &folder.sim_robot_args(port), &dir)?;
        sim_robot.wait_for("ready krc_addr=", READY_TIMEOUT)?;
        let mut pipeline = Pipeline {
            folder,
            programs,
            daemon,
            sim_robot,
            vision: None,
            vision_starts: 0,
            live_urls,
        };
        pipeline.start_vision()?;
        Ok(pipeline)
    }

    /// (Re)starts the vision service and waits for its first published estimate.
    pub fn start_vision(&mut self) -> Result<()> {
        self.vision_starts += 1;
        let name = if self.vision_starts == 1 {
            "vision".to_string()
        } else {
            format!("vision-{}", self.vision_starts)
        };
        let mut args = vec!["run".into(), "--config".into(), path_arg(&self.folder.vision_toml)];
        if self.vision_starts == 1 {
            args.extend(["--stats".into(), path_arg(&self.folder.dir.join("vision-stats.json"))]);
        }
        let host = match &self.folder.options.vision_host {
            Some(h) => Some(two_hosts::Entry::new(h)?),
            None => None,
        };
        let mut vision = NodeProcess::spawn_on(&name, &self.programs.vision, &args, &self.folder.dir, host)?;
        if self.folder.options.live.is_some() {
            let url = live_url(&vision.wait_for(trocar_recording::LIVE_VIEW, READY_TIMEOUT)?)?;
            self.live_urls.truncate(1);
            self.live_urls.push(url);
        }
        vision.wait_for("ready vision", READY_TIMEOUT)?;
        self.vision = Some(vision);
        Ok(())
    }

    /// SIGKILL the vision service (a crash).
    pub fn kill_vision(&mut self) -> Result<()> {
        if let Some(mut v) = self.vision.take() {
            v.kill()?;
        }
        Ok(())
    }

    /// Waits for the daemon to end its run (`run.duration_s`), then stops sim-robot and vision
    /// with SIGINT so they write their reports.
    pub fn finish(mut self) -> Result<RunFolder> {
        let limit = Duration::from_secs_f64(self.folder.options.duration_s + 60.0);
        let status = self
            .daemon
            .wait_exit(limit)?
            .with_context(|| format!("the daemon did not finish within {:.0} s", limit.as_secs_f64()))?;
        if !status.success() {
            bail!("the daemon failed ({status}):\n{}", self.daemon.stderr_tail());
        }
        let grace = Duration::from_secs(20);
        if let Some(mut v) = self.vision.take() {
            let s = v.stop(grace)?;
            if !s.success() {
                bail!("the vision service failed ({s}):\n{}", v.stderr_tail());
            }
        }
        let s = self.sim_robot.stop(grace)?;
        if !s.success() {
            bail!("sim-robot failed ({s}):\n{}", self.sim_robot.stderr_tail());
        }
        Ok(self.folder)
    }
}

/// The address of a live-view announcement.
fn live_url(line: &str) -> Result<String> {
    trocar_recording::live_url_in(line)
        .filter(|url| url.starts_with("ws://"))
        .map(str::to_string)
        .with_context(|| format!("a live-view line without an address: {line}"))
}

fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

//! A child process of the pipeline: started with its output captured to log files, waited on
//! until it prints its `ready …` line, stopped with SIGINT (the processes' clean shutdown),
//! killed if it does not exit in time, and never left behind (`Drop` kills it).

use anyhow::{anyhow, bail, Context, Result};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

pub struct NodeProcess {
    pub name: String,
    child: Option<Child>,
    /// Stdout lines, as they arrive (also written to `<name>.stdout.log`).
    lines: Receiver<String>,
    pub stderr_log: PathBuf,
}

impl NodeProcess {
    /// Starts `program args…`; stdout goes to `dir/<name>.stdout.log` (and to [`Self::wait_for`]),
    /// stderr to `dir/<name>.stderr.log`.
    pub fn spawn(name: &str, program: &Path, args: &[String], dir: &Path) -> Result<Self> {
        let stderr_log = dir.join(format!("{name}.stderr.log"));
        let stderr = std::fs::File::create(&stderr_log).with_context(|| format!("create {}", stderr_log.display()))?;
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .with_context(|| format!("{name}: cannot start {}", program.display()))?;
        let stdout = child.stdout.take().ok_or_else(|| anyhow!("{name}: no stdout"))?;
        let mut log = std::fs::File::create(dir.join(format!("{name}.stdout.log")))?;
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = writeln!(log, "{line}");
                // Nobody listening any more is fine: keep draining into the log.
                let _ = tx.send(line);
            }
        });
        Ok(Self {
            name: name.to_string(),
            child: Some(child),
            lines: rx,
            stderr_log,
        })
    }

    /// Waits for a stdout line starting with `prefix` and returns it; fails with the tail of the
    /// process's stderr if it exits or `timeout` passes first.
    pub fn wait_for(&mut self, prefix: &str, timeout: Duration) -> Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left.min(Duration::from_millis(200))) {
                Ok(line) if line.starts_with(prefix) => return Ok(line),
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                    if let Some(status) = self.try_status()? {
                        bail!(
                            "{} exited ({status}) before printing `{prefix}`; stderr:\n{}",
                            self.name,
                            self.stderr_tail()
                        );
                    }
                    if Instant::now() >= deadline {
                        bail!(
                            "{} printed no `{prefix}` line within {:.0} s; stderr:\n{}",
                            self.name,
                            timeout.as_secs_f64(),
                            self.stderr_tail()
                        );
                    }
                }
            }
        }
    }

    /// The exit status if the process has ended.
    pub fn try_status(&mut self) -> Result<Option<ExitStatus>> {
        match self.child.as_mut() {
            Some(c) => Ok(c.try_wait()?),
            None => Ok(None),
        }
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Waits up to `timeout` for the process to end by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<Option<ExitStatus>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_status()? {
                return Ok(Some(s));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            // Polling a child's exit (no blocking wait with a timeout in std).
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGINT (the clean shutdown every trocar process handles), then SIGKILL after `grace`.
    pub fn stop(&mut self, grace: Duration) -> Result<ExitStatus> {
        let Some(pid) = self.pid() else {
            bail!("{}: already stopped", self.name);
        };
        if self.try_status()?.is_none() {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGINT) };
        }
        if let Some(s) = self.wait_exit(grace)? {
            self.child = None;
            return Ok(s);
        }
        self.kill()?;
        bail!(
            "{} did not stop within {:.1} s of SIGINT: killed",
            self.name,
            grace.as_secs_f64()
        )
    }

    /// SIGKILL (a crash, for tests) and reap.
    pub fn kill(&mut self) -> Result<()> {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        Ok(())
    }

    /// The last lines of stderr (for error messages).
    pub fn stderr_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.stderr_log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.kill();
    }
}

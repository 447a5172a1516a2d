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
        Self::spawn_on(name, program, args, dir, None)
    }

    /// [`NodeProcess::spawn`] on another "host" (`two_hosts`: its own network and time
    /// namespaces), or here with `None`.
    pub fn spawn_on(
        name: &str,
        program: &Path,
        args: &[String],
        dir: &Path,
        host: Option<crate::two_hosts::Entry>,
    ) -> Result<Self> {
        let stderr_log = dir.join(format!("{name}.stderr.log"));
        let stderr = std::fs::File::create(&stderr_log).with_context(|| format!("create {}", stderr_log.display()))?;
        let mut command = Command::new(program);
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr);
        // A killed test or demo (SIGKILL, a CI timeout) runs no `Drop`: the kernel then kills
        // the child, which would otherwise run on (vision with `frames = 0` runs forever) and
        // load every later test. The signal follows the *thread* that spawned the child, so a
        // pipeline is started and finished on one thread (the test's, the demo's main).
        // SAFETY: `prctl` is async-signal-safe and touches no memory of the parent.
        unsafe {
            use std::os::unix::process::CommandExt;
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                match &host {
                    Some(entry) => entry.enter(),
                    None => Ok(()),
                }
            });
        }
        let mut child = command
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Set in the re-invoked test binary: start a child and wait to be killed.
    const PARENT_ROLE: &str = "TROCAR_TEST_NODE_PARENT_DIR";

    /// Whether `pid` has ended (gone, or a zombie nobody has reaped yet).
    fn ended(pid: u32) -> bool {
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            // The state follows the parenthesised command name.
            Ok(stat) => stat
                .rsplit(')')
                .next()
                .is_some_and(|rest| rest.trim_start().starts_with('Z')),
            Err(_) => true,
        }
    }

    #[test]
    fn a_killed_parent_takes_its_node_processes_with_it() {
        if let Ok(dir) = std::env::var(PARENT_ROLE) {
            // The parent's role: a node that would run for ten minutes, then wait for SIGKILL.
            let node =
                NodeProcess::spawn("sleeper", Path::new("/bin/sleep"), &["600".into()], Path::new(&dir)).unwrap();
            println!("child {}", node.child.as_ref().unwrap().id());
            loop {
                std::thread::park();
            }
        }
        let dir = std::env::temp_dir().join(format!("trocar-node-parent-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut parent = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "process::tests::a_killed_parent_takes_its_node_processes_with_it",
                "--nocapture",
            ])
            .env(PARENT_ROLE, &dir)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = BufReader::new(parent.stdout.take().unwrap());
        let child: u32 = stdout
            .lines()
            .map_while(Result::ok)
            .find_map(|l| l.strip_prefix("child ").map(|p| p.trim().parse().unwrap()))
            .expect("the parent printed its child's pid");
        assert!(!ended(child), "the node is running before its parent dies");
        parent.kill().unwrap();
        parent.wait().unwrap();
        // The kernel delivers the death signal as the parent exits; allow it a moment.
        let deadline = Instant::now() + Duration::from_secs(10);
        while !ended(child) && Instant::now() < deadline {
            std::thread::yield_now();
        }
        assert!(ended(child), "the node {child} outlived its SIGKILLed parent");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! Real-time setup of the loop thread: SCHED_FIFO priority, mlockall, CPU pinning. Each step is
//! optional; one that is not permitted (no CAP_SYS_NICE / RLIMIT_MEMLOCK, as in containers and
//! CI) prints a clear warning naming the fix and the daemon continues with normal scheduling.

use super::config::RtConfig;

/// What was applied (for the run's metrics.json) and the warnings printed.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RtReport {
    pub fifo_priority: Option<i32>,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub warnings: Vec<String>,
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Apply `config` to the calling thread (call it from the loop thread, before the loop).
pub fn apply(config: &RtConfig) -> RtReport {
    let mut report = RtReport::default();
    if config.lock_memory {
        // SAFETY: plain syscall with flag arguments.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            report.memory_locked = true;
        } else {
            report.warnings.push(format!(
                "rt.lock_memory: mlockall failed ({}); page faults may stall the loop — raise `ulimit -l` or run with CAP_IPC_LOCK",
                errno_text()
            ));
        }
    }
    if let Some(cpu) = config.cpu {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes inside it; pid 0 = this thread.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if ok {
            report.cpu = Some(cpu);
        } else {
            report.warnings.push(format!(
                "rt.cpu: cannot pin the loop to CPU {cpu} ({}); check `nproc` and isolcpus",
                errno_text()
            ));
        }
    }
    if let Some(priority) = config.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: valid sched_param; pid 0 = this thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            report.fifo_priority = Some(priority);
        } else {
            report.warnings.push(format!(
                "rt.fifo_priority: SCHED_FIFO {priority} not permitted ({}); running with normal scheduling — \
                 grant CAP_SYS_NICE or set `rtprio` in /etc/security/limits.conf",
                errno_text()
            ));
        }
    }
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    report
}

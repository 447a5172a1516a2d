//! The control daemon: the process next to the KRC (docs/operations.md).
//!
//! | file | concept |
//! |---|---|
//! | `config` | TOML config, validated with errors that name the field |
//! | `rt` | SCHED_FIFO, mlockall, CPU pinning, with clear warnings |
//! | `robot` | the `Robot` trait (wait for state / write torque, with the stop's joint hold): FRI over UDP, in-process simulator |
//! | `inputs` | transport ports, scripted / master operator |
//! | `trocar` | vision's trocar gated (quality, speed, step), frozen at the last good, predicted on one clock |
//! | `slew` | the X_d speed limit every operator passes through (path and master jumps) |
//! | `state_machine` | modes, command table, trocar-registration recorder |
//! | `supervisor` | typed reasons and reactions, the table that joins them, latches and throttles |
//! | `torque` | the torque shaper: NaN guard, hand-over blend, rate limit, clamp |
//! | `entry_hold` | bumpless teleop entry: the load the KRC was holding, carried and faded |
//! | `stop_hold` | the stop's hand-over to the KRC's joint impedance |
//! | `blackbox` | the last cycles, dumped on every stop |
//! | `stats` | fixed-bucket histograms of compute time and wake-up jitter |
//! | `log` | `Copy` log records through a bounded lock-free SPSC ring (`rtrb`) |
//! | `writer` | non-RT writer thread: the recording, events.jsonl, cycles.csv, black-box dumps |
//! | `scene` | the arm's link transforms, poses and scene (shaft, trocar, wall) as Foxglove messages |
//! | `channels` | the recording's topics and its JSON message types |
//! | `tick_io` | what one tick reads (`TickInput`: sample, arrivals, clock) and writes (`TickOutput`) |
//! | `tick` | the allocation-free loop body: observe → supervise → mode → command → emit |
//! | `replay` | the replay log (`inputs.bin`) and `replay RUN_DIR`: re-run the tick, compare torques |
//! | `run` | run folder, loop driver, metrics.json |
//! | `metrics` | metrics.json as one typed record (`RunMetrics`), shared by its writer and its readers |

pub mod blackbox;
pub mod channels;
pub mod cli;
pub mod config;
pub mod ctl;
pub mod entry_hold;
pub mod inputs;
pub mod log;
pub mod metrics;
pub mod path_follower;
pub mod replay;
pub mod robot;
pub mod rt;
pub mod run;
pub mod scene;
pub mod slew;
pub mod state_machine;
pub mod stats;
pub mod stop_hold;
pub mod supervisor;
pub mod tick;
pub mod tick_io;
pub mod torque;
pub mod trocar;
pub mod writer;

pub use config::DaemonConfig;
pub use robot::{FriRobot, Robot, Sample, SimRobot, Wait};
pub use run::{run_daemon, RunSummary};
pub use supervisor::{Reaction, Reason, SafetyEvent};
pub use tick::Tick;
pub use tick_io::{Arrivals, Stamped, TickInput, TickOutput};

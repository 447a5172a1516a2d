//! Flange poses from a control-daemon run log instead of a hand-made CSV.
//!
//! The daemon's `log.mcap` carries `/joint_states` (JSON `trocar_recording::records::JointStates`, read here as that struct: `{"time_s", "position": [7], …}`) but no flange
//! orientation, so the poses are recomputed here with the daemon's own kinematic model
//! (`trocar_model::lwr4plus`, the shipped URDF) — the same forward kinematics the
//! daemon used when the samples were taken. The flange is the origin of `lwr_link_7` (the
//! flange face; see `control/robots/lwr4plus.urdf`) unless another frame is named.
//!
//! Sample selection: the logged sample nearest to each requested time, or every `step_s`
//! between two times (a pivot recording is a time window, a hand-eye recording a list of
//! image capture times).

use std::path::Path;

use nalgebra::{Isometry3, Rotation3, SVector, Translation3, UnitQuaternion};
use trocar_model::{lwr4plus, Data};
use trocar_recording::records::JointStates;

use crate::poses::FlangePose;

/// Which logged samples to turn into poses.
#[derive(Debug, Clone, PartialEq)]
pub enum Selection {
    /// The sample nearest to each time (s, daemon clock).
    At(Vec<f64>),
    /// Every `step_s` from `from_s` to `to_s`.
    Every { from_s: f64, to_s: f64, step_s: f64 },
}

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: cannot read: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{path}: not a readable MCAP file: {reason}")]
    Mcap { path: String, reason: String },
    #[error("{path}: /joint_states message {index}: {reason}")]
    Message { path: String, index: usize, reason: String },
    #[error("{path}: no /joint_states messages (was the log written with mcap enabled?)")]
    Empty { path: String },
    #[error("{path}: requested time {time_s:.3} s is {gap_s:.3} s from the nearest sample (log spans {first_s:.3}–{last_s:.3} s)")]
    NoSample {
        path: String,
        time_s: f64,
        gap_s: f64,
        first_s: f64,
        last_s: f64,
    },
    #[error("frame `{0}` is not in the robot model")]
    Frame(String),
}

/// `(time_s, q)` of every `/joint_states` message, in log order.
pub fn joint_states(path: &Path) -> Result<Vec<(f64, [f64; 7])>, LogError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|error| LogError::Io { path: p.clone(), error })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| LogError::Mcap {
        path: p.clone(),
        reason: e.to_string(),
    })?;
    let mut out = Vec::new();
    for (index, msg) in stream.enumerate() {
        let msg = msg.map_err(|e| LogError::Mcap {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        if msg.channel.topic != "/joint_states" {
            continue;
        }
        let bad = |reason: String| LogError::Message {
            path: p.clone(),
            index,
            reason,
        };
        let states: JointStates = serde_json::from_slice(&msg.data).map_err(|e| bad(e.to_string()))?;
        if !states.position.iter().all(|x| x.is_finite()) {
            return Err(bad("`position` holds a non-finite value".into()));
        }
        let t = states.time_s;
        let q: [f64; 7] = states
            .position
            .try_into()
            .map_err(|q: Vec<f64>| bad(format!("`position` has {} joints, expected 7", q.len())))?;
        out.push((t, q));
    }
    if out.is_empty() {
        return Err(LogError::Empty { path: p });
    }
    Ok(out)
}

/// Flange poses (T_base_flange) at the selected samples, labelled `t=<time>`.
pub fn flange_poses(path: &Path, selection: &Selection, flange_frame: &str) -> Result<Vec<FlangePose>, LogError> {
    let states = joint_states(path)?;
    let model = lwr4plus();
    let frame = model
        .frame_id(flange_frame)
        .map_err(|_| LogError::Frame(flange_frame.into()))?;
    let mut data = Data::<7>::new();
    let times: Vec<f64> = match selection {
        Selection::At(t) => t.clone(),
        Selection::Every { from_s, to_s, step_s } => {
            let n = ((to_s - from_s) / step_s).floor().max(0.0) as usize;
            (0..=n).map(|k| from_s + k as f64 * step_s).collect()
        }
    };
    let (first, last) = (states[0].0, states[states.len() - 1].0);
    // Nearest sample; a request more than 50 ms away from any sample is a wrong time, not a pose.
    let nearest = |t: f64| {
        let (i, gap) = states
            .iter()
            .enumerate()
            .map(|(i, s)| (i, (s.0 - t).abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, f64::INFINITY));
        (gap <= 0.05).then_some(i).ok_or(LogError::NoSample {
            path: path.display().to_string(),
            time_s: t,
            gap_s: gap,
            first_s: first,
            last_s: last,
        })
    };
    times
        .iter()
        .map(|&t| {
            let i = nearest(t)?;
            let (time_s, q) = states[i];
            model.forward_kinematics(&mut data, &SVector::<f64, 7>::from(q));
            let x = model.frame_placement(&data, frame);
            let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(x.rot));
            Ok(FlangePose {
                label: format!("t={time_s:.3}"),
                line: i,
                t_base_flange: Isometry3::from_parts(Translation3::from(x.trans), rot),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A log like the daemon's: `/joint_states` JSON messages (and another topic to skip).
    fn write_log(path: &Path, samples: &[(f64, [f64; 7])]) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .create(file)
            .unwrap();
        let meta = BTreeMap::new();
        let schema = w.add_schema("trocar.JointState", "jsonschema", b"{}").unwrap();
        let joint = w.add_channel(schema, "/joint_states", "json", &meta).unwrap();
        let other = w.add_channel(schema, "/errors", "json", &meta).unwrap();
        for (k, (t, q)) in samples.iter().enumerate() {
            let header = |channel_id| mcap::records::MessageHeader {
                channel_id,
                sequence: k as u32,
                log_time: (t * 1e9) as u64,
                publish_time: (t * 1e9) as u64,
            };
            let states = JointStates {
                timestamp: Default::default(),
                time_s: *t,
                name: (1..=7).map(|j| format!("lwr_joint_{j}")).collect(),
                position: q.to_vec(),
                velocity: q.to_vec(),
                effort: vec![0.0; 7],
                effort_commanded: vec![0.0; 7],
                effort_sent: vec![0.0; 7],
                effort_external: vec![0.0; 7],
            };
            let msg = serde_json::to_string(&states).unwrap();
            w.write_to_known_channel(&header(joint), msg.as_bytes()).unwrap();
            w.write_to_known_channel(&header(other), b"{\"time_s\": 0}").unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn log_samples_become_the_models_flange_poses() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.mcap");
        let samples: Vec<(f64, [f64; 7])> = (0..100)
            .map(|k| {
                let t = k as f64 * 0.01;
                (t, std::array::from_fn(|j| 0.3 * (t * (j + 1) as f64).sin()))
            })
            .collect();
        write_log(&path, &samples);
        let poses = flange_poses(&path, &Selection::At(vec![0.5, 0.234]), "lwr_link_7").unwrap();
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[0].label, "t=0.500");
        assert_eq!(poses[1].label, "t=0.230");
        let model = lwr4plus();
        let mut data = Data::<7>::new();
        model.forward_kinematics(&mut data, &SVector::<f64, 7>::from(samples[50].1));
        let x = model.frame_placement(&data, model.frame_id("lwr_link_7").unwrap());
        assert!((poses[0].t_base_flange.translation.vector - x.trans).norm() < 1e-12);
        assert!((poses[0].t_base_flange.rotation.to_rotation_matrix().into_inner() - x.rot).norm() < 1e-9);
        let every = flange_poses(
            &path,
            &Selection::Every {
                from_s: 0.1,
                to_s: 0.5,
                step_s: 0.1,
            },
            "lwr_link_7",
        )
        .unwrap();
        assert_eq!(every.len(), 5);
        let e = flange_poses(&path, &Selection::At(vec![3.0]), "lwr_link_7")
            .unwrap_err()
            .to_string();
        assert!(e.contains("3.000 s") && e.contains("0.000–0.990"), "{e}");
        assert!(matches!(
            flange_poses(&path, &Selection::At(vec![0.1]), "no_such_link"),
            Err(LogError::Frame(_))
        ));
    }
}

//! Vision's recording and live view (issue 14), with the real `trocar-vision` process on a
//! synthetic camera: a Foxglove WebSocket client subscribes while it runs and decodes what it
//! receives at the advertised rates; afterwards the MCAP file is read with the `mcap` Python
//! reader in the project venv (scripts/observability/check_mcap.py): every channel decodes, the
//! JPEGs decode to the calibration's size, annotations sit on image timestamps, the covariances
//! are valid, the frames form one tree rooted at the base.

mod common;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use foxglove::Decode;
use opencv::prelude::*;
use trocar_recording::client::LiveClient;
use trocar_vision::recording::{self, TrocarEstimateRecord};
use trocar_vision::stats::RunStats;

const BIN: &str = env!("CARGO_BIN_EXE_trocar-vision");
const FPS: f64 = 30.0;
const FRAMES: u64 = 180;
const IMAGE_HZ: f64 = 10.0;

#[test]
fn a_live_client_and_the_mcap_reader_see_the_camera_its_annotations_and_the_estimate_with_covariance() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = common::synthetic_run_config(
        dir.path(),
        "recording",
        &format!("frames = {FRAMES}\nfps = {FPS}\nrealtime = true\nsupersample = 2"),
        &format!(
            "[[paths]]\nname = \"sine\"\nshape = \"sine\"\nlength_m = 0.15\namplitude_m = 0.04\nperiods = 1.0\n\
             [recording]\nmcap = \"vision.mcap\"\nimage_hz = {IMAGE_HZ}\n"
        ),
    );
    let stats_path = dir.path().join("stats.json");
    let mut child = Command::new(BIN)
        .args(["run", "--config"])
        .arg(&cfg)
        .arg("--stats")
        .arg(&stats_path)
        .args(["--live", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let url = loop {
        let line = lines
            .recv_timeout(Duration::from_secs(60))
            .expect("no live address printed");
        if let Some(url) = trocar_recording::live_url_in(&line) {
            break url.to_string();
        }
        assert!(!line.starts_with("ready"), "ready before the live address");
    };
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    let topics = [recording::IMAGE, recording::ANNOTATIONS, recording::TROCAR_ESTIMATE];
    let mut client = LiveClient::connect(&url, &topics, Duration::from_millis(200)).unwrap();
    // (count, first, last) per topic, while the source runs (6 s of frames).
    let mut received: HashMap<String, (u32, Instant, Instant)> = HashMap::new();
    let mut tracked_with_covariance = 0;
    // Until the source ends and the service exits (the server then closes the connection).
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        let m = match client.receive() {
            Ok(Some(m)) => m,
            Ok(None) if child.try_wait().unwrap().is_some() => break,
            Ok(None) => continue,
            Err(e) => {
                eprintln!("live client: {e:#}");
                break;
            }
        };
        match m.topic.as_str() {
            recording::IMAGE => {
                let image = foxglove::messages::CompressedImage::decode(m.payload.as_slice()).unwrap();
                assert_eq!(image.format, "jpeg");
                let bytes = opencv::core::Vector::<u8>::from_slice(&image.data);
                let decoded = opencv::imgcodecs::imdecode(&bytes, opencv::imgcodecs::IMREAD_UNCHANGED).unwrap();
                assert_eq!((decoded.cols(), decoded.rows()), (800, 600), "the camera's size");
            }
            recording::ANNOTATIONS => {
                let a = foxglove::messages::ImageAnnotations::decode(m.payload.as_slice()).unwrap();
                assert!(a.timestamp.is_some());
            }
            _ => {
                let e: TrocarEstimateRecord = serde_json::from_slice(&m.payload).unwrap();
                if e.status == "Tracking" && e.covariance_m2.is_some() {
                    tracked_with_covariance += 1;
                }
            }
        }
        let now = Instant::now();
        received
            .entry(m.topic.clone())
            .and_modify(|e| {
                e.0 += 1;
                e.2 = now;
            })
            .or_insert((1, now, now));
    }
    eprintln!(
        "subscribed to {:?}; received {:?}",
        client.subscribed().collect::<Vec<_>>(),
        received.iter().map(|(t, v)| (t, v.0)).collect::<Vec<_>>()
    );
    drop(client);
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");

    // The run's own account of the recording.
    let stats: RunStats = serde_json::from_str(&std::fs::read_to_string(&stats_path).unwrap()).unwrap();
    let r = stats.recording.expect("stats.json has the recording's report");
    eprintln!("recording: {r:?}; the source delivered {:.1} fps", stats.fps);
    assert_eq!(
        r.frames + r.dropped_in_queue,
        stats.frames,
        "every frame recorded or counted as dropped"
    );
    assert_eq!((r.write_errors, r.dropped_messages, r.mcap_segments), (0, 0, 1));
    // Images every 1 / image_hz of capture time: every third frame at 30 fps; a slower
    // synthetic source (rendering on a loaded machine) rounds the interval up to whole frames.
    let frames_per_image = (FPS / IMAGE_HZ).round() as u64;
    assert!(
        r.images >= r.frames / (frames_per_image + 1) && r.images <= r.frames / frames_per_image + 1,
        "{} images of {} frames",
        r.images,
        r.frames
    );

    // Live: every image and estimate reached the client (but those before it subscribed), at
    // the rate the service produced them.
    for (topic, recorded, rate) in [
        (
            recording::IMAGE,
            r.images,
            stats.fps * r.images as f64 / r.frames as f64,
        ),
        (
            recording::ANNOTATIONS,
            r.images,
            stats.fps * r.images as f64 / r.frames as f64,
        ),
        (recording::TROCAR_ESTIMATE, r.frames, stats.fps),
    ] {
        let (n, first, last) = received
            .get(topic)
            .copied()
            .unwrap_or_else(|| panic!("nothing live on {topic}"));
        let span = last.duration_since(first).as_secs_f64();
        let measured = (n - 1) as f64 / span;
        eprintln!("{topic}: {n} live of {recorded} recorded, {measured:.1} Hz (produced at {rate:.1} Hz)");
        assert!(u64::from(n) + 3 >= recorded, "{topic}: {n} live of {recorded}");
        assert!(
            (0.8 * rate..=1.25 * rate).contains(&measured),
            "{topic}: {measured:.1} Hz live against {rate:.1} Hz produced"
        );
    }
    assert!(
        tracked_with_covariance > 30,
        "{tracked_with_covariance} tracked estimates with a covariance"
    );

    // The file, as Foxglove would read it.
    let report = trocar_recording::check::check_mcap(&dir.path().join("vision.mcap"), "lwr_base").unwrap();
    eprintln!("{report:#}");
    assert_eq!(report["errors"], serde_json::json!([]), "messages that do not decode");
    let channels = report["channels"].as_object().unwrap();
    for (topic, schema) in [
        (recording::IMAGE, "foxglove.CompressedImage"),
        (recording::CALIBRATION, "foxglove.CameraCalibration"),
        (recording::ANNOTATIONS, "foxglove.ImageAnnotations"),
        (recording::TROCAR, "foxglove.PoseInFrame"),
        (recording::SCENE, "foxglove.SceneUpdate"),
        (recording::TF, "foxglove.FrameTransforms"),
    ] {
        let c = channels.get(topic).unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c["schema"], schema, "{topic}");
    }
    assert_eq!(channels[recording::TROCAR_ESTIMATE]["schema_encoding"], "jsonschema");
    for (topic, c) in channels {
        assert_eq!(c["messages"], c["decoded"], "{topic}: every message decodes");
        assert_eq!(c["monotonic"], true, "{topic}: log times go forward");
    }
    let images = report["images"]["count"].as_u64().unwrap();
    assert_eq!(images, r.images, "every recorded image is in the file");
    assert_eq!(report["images"]["sizes"], serde_json::json!(["800x600"]));
    assert_eq!(report["images"]["calibration_sizes"], serde_json::json!(["800x600"]));
    // The image panel shows annotations with the image they belong to.
    assert_eq!(report["annotations"]["count"], images);
    assert_eq!(report["annotations"]["at_an_image_stamp"], images);
    assert!(report["annotations"]["with_markers"].as_u64().unwrap() >= images * 9 / 10);
    let cov = &report["covariance"];
    assert!(cov["records"].as_u64().unwrap() > 100, "{cov}");
    assert_eq!(cov["psd"], cov["records"], "a covariance that is not PSD");
    assert_eq!(
        cov["diagonal_matches_std"], cov["records"],
        "σ published ≠ √diag(covariance)"
    );
    // base → camera → board: one tree rooted at the robot's base.
    assert_eq!(report["tf"]["unrooted"], serde_json::json!([]));
    assert_eq!(report["tf"]["roots"], serde_json::json!(["lwr_base"]));
    assert_eq!(
        report["tf"]["frames"],
        serde_json::json!(["board", "camera", "lwr_base"])
    );
    assert_eq!(report["stamp_mismatch"], 0, "a message stamp that is not its log time");
    let names: Vec<&str> = report["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["vision.toml", "camera_info.yaml"]);
}

"""Read a trocar MCAP recording with the `mcap` Python reader, as Foxglove would, and report
what a test checks (docs/observability.md): every channel's schema is a Foxglove standard schema
(protobuf, `foxglove.*`) or a JSON schema; every message decodes; the frame transforms form one
tree rooted at the base; the URDF is in the file; timestamps are monotonic on one clock. For
vision's recording also: every JPEG decodes (OpenCV) to the calibration's size, annotations
carry an image's timestamp, and each covariance is symmetric positive semi-definite with the
published standard deviations on its diagonal.

Usage: check_mcap.py FILE.mcap BASE_FRAME  → one JSON object on stdout (the test asserts on it).
"""
import json
import sys
from collections import defaultdict

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path, base):
    report = {
        "channels": {},
        "errors": [],
        "metadata": {},
        "attachments": [],
    }
    factory = DecoderFactory()
    decoders = {}
    last_log_time = {}
    stamp_mismatch = 0
    parents = {}
    tf_messages = 0
    robot_description = None
    first, last = None, None
    image_stamps = set()
    image_sizes = set()
    calibration_sizes = set()
    annotation_stamps = []
    annotations_with_markers = 0
    covariance = {"records": 0, "psd": 0, "diagonal_matches_std": 0}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema_id, schema in summary.schemas.items():
            pass
        for meta in reader.iter_metadata():
            report["metadata"][meta.name] = dict(meta.metadata)
        for att in reader.iter_attachments():
            report["attachments"].append({"name": att.name, "media_type": att.media_type, "bytes": len(att.data)})
        f.seek(0)
        reader = make_reader(f)
        counts = defaultdict(int)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            entry = report["channels"].setdefault(
                topic,
                {
                    "schema": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "message_encoding": channel.message_encoding,
                    "messages": 0,
                    "decoded": 0,
                    "monotonic": True,
                },
            )
            entry["messages"] += 1
            first = message.log_time if first is None else min(first, message.log_time)
            last = message.log_time if last is None else max(last, message.log_time)
            if topic in last_log_time and message.log_time < last_log_time[topic]:
                entry["monotonic"] = False
            last_log_time[topic] = message.log_time
            try:
                if channel.message_encoding == "protobuf":
                    key = schema.id
                    if key not in decoders:
                        decoders[key] = factory.decoder_for("protobuf", schema)
                    decoded = decoders[key](message.data)
                    stamp = getattr(decoded, "timestamp", None)
                    if stamp is not None and decoded.HasField("timestamp"):
                        ns = stamp.seconds * 1_000_000_000 + stamp.nanos
                        if ns != message.log_time:
                            stamp_mismatch += 1
                    if schema.name == "foxglove.CompressedImage":
                        image = cv2.imdecode(np.frombuffer(decoded.data, np.uint8), cv2.IMREAD_UNCHANGED)
                        if image is None:
                            raise ValueError(f"{decoded.format} image does not decode")
                        image_sizes.add(f"{image.shape[1]}x{image.shape[0]}")
                        image_stamps.add(message.log_time)
                    if schema.name == "foxglove.CameraCalibration":
                        calibration_sizes.add(f"{decoded.width}x{decoded.height}")
                    if schema.name == "foxglove.ImageAnnotations":
                        annotation_stamps.append(message.log_time)
                        if any(p.type == 2 and len(p.points) == 4 for p in decoded.points):
                            annotations_with_markers += 1
                    if schema.name == "foxglove.FrameTransforms":
                        tf_messages += 1
                        for t in decoded.transforms:
                            previous = parents.setdefault(t.child_frame_id, t.parent_frame_id)
                            if previous != t.parent_frame_id:
                                report["errors"].append(f"{t.child_frame_id} has two parents")
                elif channel.message_encoding == "json":
                    decoded = json.loads(message.data)
                    json_schema = json.loads(schema.data)
                    missing = [k for k in json_schema.get("required", []) if k not in decoded]
                    if missing:
                        raise ValueError(f"missing {missing}")
                    if topic == "/robot_description":
                        robot_description = decoded["data"]
                    if decoded.get("covariance_m2") is not None:
                        c = np.array(decoded["covariance_m2"]).reshape(3, 3)
                        std = np.array(decoded["position_std_m"])
                        covariance["records"] += 1
                        if np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() >= -1e-18:
                            covariance["psd"] += 1
                        if np.allclose(np.sqrt(np.diag(c)), std, rtol=1e-6, atol=1e-12):
                            covariance["diagonal_matches_std"] += 1
                    ts = decoded.get("timestamp")
                    if isinstance(ts, dict):
                        ns = ts["sec"] * 1_000_000_000 + ts["nsec"]
                        if ns != message.log_time:
                            stamp_mismatch += 1
                else:
                    raise ValueError(f"unknown encoding {channel.message_encoding}")
                entry["decoded"] += 1
            except Exception as e:  # noqa: BLE001 - reported, the test fails on it
                if len(report["errors"]) < 20:
                    report["errors"].append(f"{topic}: {e}")
    # The transform tree: every frame reaches the base through its parents.
    unrooted = []
    for child in parents:
        seen, node = set(), child
        while node != base:
            if node in seen or node not in parents:
                unrooted.append(child)
                break
            seen.add(node)
            node = parents[node]
    report["tf"] = {
        "messages": tf_messages,
        "frames": sorted(set(parents) | {base}),
        "unrooted": unrooted,
        "roots": sorted({p for p in parents.values() if p not in parents}),
    }
    report["urdf_bytes"] = len(robot_description or "")
    report["images"] = {
        "count": len(image_stamps),
        "sizes": sorted(image_sizes),
        "calibration_sizes": sorted(calibration_sizes),
    }
    report["annotations"] = {
        "count": len(annotation_stamps),
        "at_an_image_stamp": sum(1 for t in annotation_stamps if t in image_stamps),
        "with_markers": annotations_with_markers,
    }
    report["covariance"] = covariance
    report["stamp_mismatch"] = stamp_mismatch
    report["log_time_span_s"] = (last - first) / 1e9 if first is not None else 0.0
    # ns since the epoch: two programs' recordings on one time base overlap.
    report["log_time_first_ns"] = first
    report["log_time_last_ns"] = last
    print(json.dumps(report))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

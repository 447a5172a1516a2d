"""Read a trocar MCAP recording with the `mcap` Python reader, as Foxglove would, and report
what a test checks (docs/observability.md): every channel's schema is a Foxglove standard schema
(protobuf, `foxglove.*`) or a JSON schema; every message decodes; the frame transforms form one
tree rooted at the base; the URDF is in the file; timestamps are monotonic on one clock.

Usage: check_mcap.py FILE.mcap BASE_FRAME  → one JSON object on stdout (the test asserts on it).
"""
import json
import sys
from collections import defaultdict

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
    report["stamp_mismatch"] = stamp_mismatch
    report["log_time_span_s"] = (last - first) / 1e9 if first is not None else 0.0
    print(json.dumps(report))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

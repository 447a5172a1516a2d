#!/usr/bin/env python3
"""Cross-check trocar-vision against the OpenCV Python package on the same rendered images.

Usage: crosscheck.py --dataset DIR --rust-json FILE [--max-translation-mm 1.0] [--max-angle-deg 0.2]
       crosscheck.py --dataset DIR --poses-out FILE

DIR is a folder written by `trocar-vision render` (frame_*.png, board.toml, intrinsics.yaml,
ground_truth.json); FILE is `trocar-vision detect --json` output for those images. For each
image this script detects the board with cv2.aruco (ArucoDetector + refineDetectedMarkers,
sub-pixel corners), estimates the pose with solvePnP(IPPE) + solvePnPRefineLM, and checks:
same marker ids as Rust, and both poses within the tolerances of each other. Exit 0 = agree,
1 = disagree, 2 = setup problem (package missing, bad input).

With --poses-out (and no --rust-json) it only runs OpenCV's pipeline and writes, per image,
{"image", "ok", "n_ids", "t_cam_board" (row-major 4 x 4)} as JSON: the accuracy bench
(`cargo bench -p trocar-vision --bench accuracy`) scores those poses against the truth next to
the Rust corner and refined poses on the same images. Exit 0, or 2 for a setup problem.
"""
import argparse
import json
import re
import sys
import tomllib
from pathlib import Path

try:
    import numpy as np
    import cv2
    import cv2.aruco  # noqa: F401
except Exception as e:  # pragma: no cover - setup message
    print(
        f"crosscheck: cannot import cv2.aruco ({e}).\n"
        "Install it into the project venv:  .venv/bin/pip install 'opencv-contrib-python-headless==4.10.0.84'",
        file=sys.stderr,
    )
    sys.exit(2)


def load_intrinsics(path):
    text = Path(path).read_text()
    data = re.findall(r"data:\s*\[([^\]]*)\]", text)
    k = np.array([float(v) for v in data[0].split(",")]).reshape(3, 3)
    d = np.array([float(v) for v in data[1].split(",")]) if len(data) > 1 else np.zeros(5)
    return k, d


def make_board(spec):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec["dictionary"]))
    if spec["kind"] == "grid":
        n = spec["markers_x"] * spec["markers_y"]
        first = spec.get("first_id", 0)
        ids = np.arange(first, first + n, dtype=np.int32)
        board = cv2.aruco.GridBoard(
            (spec["markers_x"], spec["markers_y"]), spec["marker_length_m"], spec["separation_m"], d, ids
        )
    else:
        board = cv2.aruco.CharucoBoard(
            (spec["squares_x"], spec["squares_y"]), spec["square_length_m"], spec["marker_length_m"], d
        )
    return d, board


def rotation_angle_deg(a, b):
    r = a[:3, :3].T @ b[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))


def opencv_pose(detector, board, img, k, dist):
    """OpenCV's own pipeline: detect, refineDetectedMarkers, SUBPIX corners, IPPE + LM.
    Returns (T_cam_board 4 x 4 or None, ids or None)."""
    corners, ids, rejected = detector.detectMarkers(img)
    if ids is None:
        return None, None
    corners, ids, rejected, _ = detector.refineDetectedMarkers(img, board, corners, ids, rejected, k, dist)
    obj, imgp = board.matchImagePoints(corners, ids)
    if obj is None or len(obj) < 4:
        return None, ids
    ok, rvec, tvec = cv2.solvePnP(obj, imgp, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None, ids
    rvec, tvec = cv2.solvePnPRefineLM(obj, imgp, k, dist, rvec, tvec)
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(rvec)[0]
    t[:3, 3] = tvec.ravel()
    return t, ids


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--rust-json")
    ap.add_argument("--poses-out")
    ap.add_argument("--max-translation-mm", type=float, default=1.0)
    ap.add_argument("--max-angle-deg", type=float, default=0.2)
    a = ap.parse_args()
    if a.rust_json is None and a.poses_out is None:
        ap.error("one of --rust-json or --poses-out is needed")
    ds = Path(a.dataset)
    spec = tomllib.loads((ds / "board.toml").read_text())
    spec = spec.get("board", spec)
    k, dist = load_intrinsics(ds / "intrinsics.yaml")
    dictionary, board = make_board(spec)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(dictionary, params)
    gt = {f["file"]: f for f in json.loads((ds / "ground_truth.json").read_text())["frames"]}
    if a.rust_json is None:
        poses = []
        for name in sorted(gt):
            img = cv2.imread(str(ds / name), cv2.IMREAD_GRAYSCALE)
            t_py, ids = opencv_pose(detector, board, img, k, dist)
            poses.append(
                {
                    "image": name,
                    "ok": t_py is not None,
                    "n_ids": 0 if ids is None else len(ids),
                    "t_cam_board": None if t_py is None else t_py.tolist(),
                }
            )
        Path(a.poses_out).write_text(json.dumps({"opencv_python": cv2.__version__, "poses": poses}))
        sys.exit(0)
    rust = {Path(r["image"]).name: r for r in json.loads(Path(a.rust_json).read_text())}
    rows, failures = [], []
    for name in sorted(gt):
        img = cv2.imread(str(ds / name), cv2.IMREAD_GRAYSCALE)
        t_py, ids = opencv_pose(detector, board, img, k, dist)
        if t_py is None:
            failures.append(f"{name}: python found no markers")
            continue
        r = rust.get(name)
        if r is None or not r["ok"]:
            failures.append(f"{name}: rust gave no pose ({r and r['error']})")
            continue
        t_rs = np.array(r["t_cam_board"])
        t_gt = np.array(gt[name]["t_cam_board"])
        py_ids = sorted(int(i) for i in ids.ravel())
        row = {
            "image": name,
            "same_ids": py_ids == r["ids"],
            "n_ids": len(py_ids),
            "rust_vs_python_mm": float(np.linalg.norm(t_rs[:3, 3] - t_py[:3, 3]) * 1e3),
            "rust_vs_python_deg": rotation_angle_deg(t_rs, t_py),
            "python_vs_truth_mm": float(np.linalg.norm(t_py[:3, 3] - t_gt[:3, 3]) * 1e3),
            "rust_vs_truth_mm": float(np.linalg.norm(t_rs[:3, 3] - t_gt[:3, 3]) * 1e3),
        }
        rows.append(row)
        if not row["same_ids"]:
            failures.append(f"{name}: ids differ: python {py_ids} rust {r['ids']}")
        if row["rust_vs_python_mm"] > a.max_translation_mm or row["rust_vs_python_deg"] > a.max_angle_deg:
            failures.append(
                f"{name}: poses differ by {row['rust_vs_python_mm']:.3f} mm / {row['rust_vs_python_deg']:.3f} deg"
            )
    print(json.dumps({"opencv_python": cv2.__version__, "images": rows, "failures": failures}, indent=1))
    if not rows:
        print("crosscheck: no image compared", file=sys.stderr)
        sys.exit(2)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

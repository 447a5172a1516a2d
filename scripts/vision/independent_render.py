#!/usr/bin/env python3
"""Render the default board with OpenCV's own drawing, not trocar-vision's renderer, and score
trocar-vision's pose against OpenCV-Python's pipeline on those images (Vision II: the edge
refinement must not be tuned to our own renderer).

Usage: independent_render.py --out DIR [--vision target/release/trocar-vision] [--board second]
           [--ppm 32] [--supersample 8] [--distances 0.25,0.4,0.6] [--tilts 0,20,40] [--axes 0,60,120]

The board is the default 5 x 7 DICT_5X5_100 GridBoard, or with --board second the accuracy
bench's 4 x 5 DICT_4X4_50 board of 40 mm markers. The texture is
`cv2.aruco.GridBoard(...).generateImage` at --ppm pixels per mm (the board frame
of OpenCV 4.6 that trocar-vision uses: origin at marker 0's top-left corner, +x right, +y down,
fitted to the markers OpenCV detects on the flat texture, so no convention is assumed). Each view
is `cv2.warpPerspective` of that texture through the plane-induced homography into an image
--supersample times larger (bilinear), `cv2.resize(INTER_AREA)` down to 1280 x 720, a Gaussian
blur and Gaussian noise — the degradations the accuracy bench uses, a different rasteriser. No lens
distortion (the intrinsics file has zero coefficients). Writes DIR/{frame_*.png, board.toml,
intrinsics.yaml, ground_truth.json} in `trocar-vision render`'s format, runs
`trocar-vision detect --json` and `crosscheck.py --poses-out` on them, and prints the board-centre
and trocar errors (mm) per distance: p50 / p90 for trocar-vision and OpenCV, and their ratio.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

W, H, F = 1280, 720, 900.0
CX, CY = (W - 1) / 2, (H - 1) / 2
# (dictionary, markers x, markers y, marker length, separation): the default board and the
# accuracy bench's second board.
BOARDS = {
    "default": ("DICT_5X5_100", 5, 7, 0.030, 0.006),
    "second": ("DICT_4X4_50", 4, 5, 0.040, 0.008),
}
DICT, MX, MY, L, S = BOARDS["default"]


def use_board(name):
    global DICT, MX, MY, L, S, CENTRE, TROCAR, BOARD_TOML
    DICT, MX, MY, L, S = BOARDS[name]
    CENTRE = np.array([(MX * L + (MX - 1) * S) / 2, (MY * L + (MY - 1) * S) / 2, 0.0])
    TROCAR = np.array([CENTRE[0], MY * L + (MY - 1) * S + 0.04, 0.0])
    BOARD_TOML = (f'kind = "grid"\ndictionary = "{DICT}"\nmarkers_x = {MX}\nmarkers_y = {MY}\n'
                  f"marker_length_m = {L}\nseparation_m = {S}\nfirst_id = 0\nmargin_m = 0.01\n")


def intrinsics_yaml():
    k = [F, 0.0, CX, 0.0, F, CY, 0.0, 0.0, 1.0]
    p = [F, 0.0, CX, 0.0, 0.0, F, CY, 0.0, 0.0, 0.0, 1.0, 0.0]
    return (
        f"image_width: {W}\nimage_height: {H}\ncamera_name: independent\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {k}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
        f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {p}\n"
    )


def texture(ppm):
    """The board image and the affine map texture pixel -> board (x, y) in metres."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICT))
    board = cv2.aruco.GridBoard((MX, MY), L, S, dictionary)
    margin = int(round(10 * ppm))
    size = (int(round((MX * L + (MX - 1) * S) * 1000 * ppm)) + 2 * margin,
            int(round((MY * L + (MY - 1) * S) * 1000 * ppm)) + 2 * margin)
    img = board.generateImage(size, marginSize=margin, borderBits=1)
    # Fit pixel -> board on the markers detected in the flat texture (corner 0 = top-left).
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(img)
    assert ids is not None and len(ids) == MX * MY, "the flat texture must show every marker"
    px, bd = [], []
    for c, i in zip(corners, ids.ravel()):
        x0, y0 = (i % MX) * (L + S), (i // MX) * (L + S)
        for (u, v), (x, y) in zip(c[0], [(x0, y0), (x0 + L, y0), (x0 + L, y0 + L), (x0, y0 + L)]):
            px.append([u, v, 1.0])
            bd.append([x, y])
    a, res, *_ = np.linalg.lstsq(np.array(px), np.array(bd), rcond=None)
    fit = np.abs(np.array(px) @ a - np.array(bd)).max() * 1000 * ppm
    assert fit < 1.0, f"texture fit residual {fit} px"
    return img, np.vstack([a.T, [0.0, 0.0, 1.0]])


def rot(axis, angle):
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def views(distances, tilts, axes):
    for d in distances:
        for t in tilts:
            for a in axes if t else [0.0]:
                r = rot([np.cos(np.radians(a)), np.sin(np.radians(a)), 0.0], np.radians(t)) @ rot([0, 0, 1], np.radians(3.0))
                tvec = np.array([0.0, 0.0, d]) - r @ CENTRE
                m = np.eye(4)
                m[:3, :3], m[:3, 3] = r, tvec
                yield d, t, a, m


def render(tex, tex_to_board, m, ss, blur, noise, rng):
    k_ss = np.array([[ss * F, 0, ss * CX + (ss - 1) / 2], [0, ss * F, ss * CY + (ss - 1) / 2], [0, 0, 1.0]])
    plane = np.column_stack([m[:3, 0], m[:3, 1], m[:3, 3]])
    hom = k_ss @ plane @ tex_to_board
    big = cv2.warpPerspective(tex, hom, (W * ss, H * ss), flags=cv2.INTER_LINEAR, borderValue=110)
    img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA).astype(np.float64)
    img = cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--vision", default="target/release/trocar-vision")
    ap.add_argument("--distances", default="0.25,0.4,0.6")
    ap.add_argument("--tilts", default="0,20,40")
    ap.add_argument("--axes", default="0,60,120,180,240,300")
    ap.add_argument("--ppm", type=float, default=32.0, help="texture pixels per mm")
    ap.add_argument("--supersample", type=int, default=8)
    ap.add_argument("--blur", type=float, default=0.6)
    ap.add_argument("--noise", type=float, default=2.0)
    ap.add_argument("--board", choices=sorted(BOARDS), default="default")
    a = ap.parse_args()
    use_board(a.board)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "board.toml").write_text(BOARD_TOML)
    (out / "intrinsics.yaml").write_text(intrinsics_yaml())
    tex, tex_to_board = texture(a.ppm)
    rng = np.random.default_rng(7)
    frames, meta = [], []
    floats = lambda s: [float(x) for x in s.split(",")]
    for n, (d, t, ax, m) in enumerate(views(floats(a.distances), floats(a.tilts), floats(a.axes))):
        name = f"frame_{n:05d}.png"
        cv2.imwrite(str(out / name), render(tex, tex_to_board, m, a.supersample, a.blur, a.noise, rng))
        frames.append({"file": name, "t_cam_board": m.tolist()})
        meta.append((d, t, ax, m))
    (out / "ground_truth.json").write_text(json.dumps({"trocar_in_board_m": TROCAR.tolist(), "frames": frames}))
    images = [str(out / f["file"]) for f in frames]
    rust = json.loads(subprocess.run([a.vision, "detect", "--board", str(out / "board.toml"), "--intrinsics",
                                      str(out / "intrinsics.yaml"), "--json", *images],
                                     check=True, capture_output=True, text=True).stdout)
    poses = out / "opencv_poses.json"
    subprocess.run([sys.executable, str(Path(__file__).with_name("crosscheck.py")), "--dataset", str(out),
                    "--poses-out", str(poses)], check=True)
    opencv = json.loads(poses.read_text())
    opencv = {Path(p["image"]).name: p for p in (opencv if isinstance(opencv, list) else opencv["poses"])}

    def err(t_est, m, p):
        t_est = np.array(t_est)
        q = np.append(p, 1.0)
        return np.linalg.norm((t_est @ q)[:3] - (m @ q)[:3]) * 1000

    rows = {}
    for r, (d, t, ax, m) in zip(rust, meta):
        o = opencv.get(Path(r["image"]).name, {})
        e = rows.setdefault(d, {"rust": [], "cv": [], "rust_t": [], "cv_t": [], "missed": [0, 0]})
        if r["ok"]:
            e["rust"].append(err(r["t_cam_board"], m, CENTRE))
            e["rust_t"].append(err(r["t_cam_board"], m, TROCAR))
        else:
            e["missed"][0] += 1
        if o.get("ok"):
            e["cv"].append(err(o["t_cam_board"], m, CENTRE))
            e["cv_t"].append(err(o["t_cam_board"], m, TROCAR))
        else:
            e["missed"][1] += 1
    print("| distance m | views | not posed trocar-vision / OpenCV | centre p50 trocar-vision | OpenCV | ratio | centre p90 trocar-vision | OpenCV | trocar p50 trocar-vision | OpenCV |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    q = lambda v, p: float(np.percentile(v, p)) if v else float("nan")
    for d, e in sorted(rows.items()):
        n = len(e["rust"]) + e["missed"][0]
        print(f"| {d} | {n} | {e['missed'][0]} / {e['missed'][1]} | {q(e['rust'], 50):.3f} | {q(e['cv'], 50):.3f} | "
              f"{q(e['rust'], 50) / q(e['cv'], 50):.2f} | {q(e['rust'], 90):.3f} | {q(e['cv'], 90):.3f} | "
              f"{q(e['rust_t'], 50):.3f} | {q(e['cv_t'], 50):.3f} |")


if __name__ == "__main__":
    main()

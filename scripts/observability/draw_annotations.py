"""Draw one recorded camera frame with its annotations the way Foxglove's image panel shows
them: the JPEG of `/camera/image` and the `/camera/annotations` message of the same timestamp
(marker outlines, ids, board axes, trocar, AR paths, tool-tip path), drawn with OpenCV.

Usage: draw_annotations.py VISION.mcap OUT.png [FRACTION]   (FRACTION of the way through the
recording, default 0.6). Prints the timestamp and what was drawn.
"""
import sys

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def bgr(c):
    return (int(c.b * 255), int(c.g * 255), int(c.r * 255))


def main(path, out, fraction=0.6):
    factory = DecoderFactory()
    decoders = {}
    images, annotations = {}, {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic not in ("/camera/image", "/camera/annotations"):
                continue
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for("protobuf", schema)
            decoded = decoders[schema.id](message.data)
            target = images if channel.topic == "/camera/image" else annotations
            target[message.log_time] = decoded
    stamps = sorted(t for t in images if t in annotations)
    if not stamps:
        sys.exit(f"{path}: no image with annotations")
    stamp = stamps[min(len(stamps) - 1, int(fraction * len(stamps)))]
    image = cv2.imdecode(np.frombuffer(images[stamp].data, np.uint8), cv2.IMREAD_COLOR)
    a = annotations[stamp]
    pts = lambda p: np.array([[q.x, q.y] for q in p.points], np.float64)
    for p in a.points:
        xy = np.round(pts(p)).astype(np.int32)
        thickness = max(1, int(round(p.thickness)))
        if p.type == 2:  # LINE_LOOP
            cv2.polylines(image, [xy], True, bgr(p.outline_color), thickness, cv2.LINE_AA)
        elif p.type == 3:  # LINE_STRIP
            cv2.polylines(image, [xy], False, bgr(p.outline_color), thickness, cv2.LINE_AA)
        elif p.type == 4:  # LINE_LIST
            for k in range(0, len(xy) - 1, 2):
                colour = p.outline_colors[k // 2] if p.outline_colors else p.outline_color
                cv2.line(image, tuple(xy[k]), tuple(xy[k + 1]), bgr(colour), thickness, cv2.LINE_AA)
    for c in a.circles:
        centre = (int(round(c.position.x)), int(round(c.position.y)))
        cv2.circle(image, centre, int(c.diameter / 2), bgr(c.outline_color), int(c.thickness), cv2.LINE_AA)
    for t in a.texts:
        cv2.putText(image, t.text, (int(t.position.x), int(t.position.y)), cv2.FONT_HERSHEY_SIMPLEX,
                    t.font_size / 30.0, bgr(t.text_color), 1, cv2.LINE_AA)
    cv2.imwrite(out, image)
    print(f"{out}: frame at {stamp} ns, {len(a.points)} point sets, {len(a.circles)} circles, {len(a.texts)} texts")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 0.6)

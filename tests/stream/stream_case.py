#!/usr/bin/python3
"""Helpers for tests/detect_stream.sh and tests/detect_durable.sh (OpenCV + numpy only).

  video BASE.png OUT.avi N        N frames (BASE rolled sideways by i px, so every frame differs)
                                  as MJPG at 10 fps
  frames VIDEO DIR K CALIB        decodes the first K frames (the same OpenCV decoder the engine
                                  uses) to DIR/fNNNN.png and writes DIR/list.txt for detect --list
  compare JSONL OUTDIR K [first]  the JSON lines must be frames first.. first+K-1 in order, each
                                  equal to OUTDIR/fNNNN.json of single-frame detect (without the
                                  fields only one of them has: frame, source, stream_ms, wall_ms, image)
  check_lines JSONL               every line is a complete JSON object; prints the count
"""
import json
import os
import sys

import cv2
import numpy as np

STREAM_ONLY = {"frame", "source", "stream_ms", "wall_ms", "image"}


def video(base, out, n):
    img = cv2.imread(base)
    h, w = img.shape[:2]
    vw = cv2.VideoWriter(out, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    assert vw.isOpened(), "cannot open an MJPG VideoWriter"
    for i in range(n):
        vw.write(np.ascontiguousarray(np.roll(img, i, axis=1)))
    vw.release()


def frames(vid, d, k, calib):
    os.makedirs(d, exist_ok=True)
    cap = cv2.VideoCapture(vid)
    lines = []
    for i in range(k):
        ok, f = cap.read()
        assert ok, f"{vid}: frame {i} did not decode"
        cv2.imwrite(os.path.join(d, f"f{i:04d}.png"), f)
        lines.append(f"f{i:04d}.png {calib}\n")
    open(os.path.join(d, "list.txt"), "w").write("".join(lines))


def strip(j):
    return {k: v for k, v in j.items() if k not in STREAM_ONLY}


def compare(jsonl, outdir, k, first=0):
    lines = open(jsonl).read().splitlines()
    assert len(lines) == k, f"{jsonl}: {len(lines)} lines, expected {k}"
    boxes = 0
    for n, line in enumerate(lines):
        j = json.loads(line)
        i = first + n
        assert j["frame"] == i, f"line {n}: frame {j['frame']}, expected {i}"
        assert "error" not in j, f"line {n}: {j['error']}"
        ref = json.load(open(os.path.join(outdir, f"f{i:04d}.json")))
        assert strip(j) == strip(ref), f"frame {i}: the stream line differs from single-frame detect"
        boxes += len(j["objects"])
    assert boxes > 0, "no boxes in any frame: the comparison proves little"
    print(f"{k} stream lines equal single-frame detect ({boxes} boxes)")


def check_lines(jsonl):
    data = open(jsonl, "rb").read()
    assert data == b"" or data.endswith(b"\n"), f"{jsonl}: last line is incomplete"
    n = 0
    for line in data.decode().splitlines():
        assert isinstance(json.loads(line), dict)
        n += 1
    print(n)


if __name__ == "__main__":
    cmd, a = sys.argv[1], sys.argv[2:]
    if cmd == "video":
        video(a[0], a[1], int(a[2]))
    elif cmd == "frames":
        frames(a[0], a[1], int(a[2]), a[3])
    elif cmd == "compare":
        compare(a[0], a[1], int(a[2]), int(a[3]) if len(a) > 3 else 0)
    elif cmd == "check_lines":
        check_lines(a[0])
    else:
        sys.exit(f"unknown command {cmd}")

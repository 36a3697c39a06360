"""Writes the seed corpora of the fuzz harnesses (tests/fuzz/corpus/NAME/) from the bundled
test data: small goldens, the malformed weight-file cases of tests/test_weights_io.cpp, model
configs from golden metadata, calibration / label / eval files of tests/data, prompt JSON and
tiny images in every accepted format. Run from the repo root: python3 tests/fuzz/make_corpus.py
"""
import glob
import hashlib
import json
import os
import struct

import cv2
import numpy as np

ROOT = "tests/fuzz/corpus"


def put(name, data):
    if isinstance(data, str):
        data = data.encode()
    d = os.path.join(ROOT, name)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, hashlib.sha1(data).hexdigest()[:16]), "wb") as f:
        f.write(data)


def read(p):
    with open(p, "rb") as f:
        return f.read()


def st(header, data=b"", hlen=None, trunc=None):
    h = header.encode()
    b = struct.pack("<Q", len(h) if hlen is None else hlen) + h + data
    return b if trunc is None else b[:trunc]


# ---- weights: small valid files + the malformed cases
goldens = sorted(glob.glob("tests/golden/*.safetensors"), key=os.path.getsize)
for p in goldens[:6]:
    put("weights", read(p))
d16 = bytes(16)
ok = '"a":{"dtype":"F32","shape":[2,2],"data_offsets":[0,16]}'
for h, data in [
    ("{}", b""), ("[1,2,3]", b""), ('{"a":{"shape":[4],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"F64","shape":[2],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"F32","shape":[-4],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"F32","shape":[4294967296,4294967296,4],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"F32","shape":[1,1,1,1,1,1,4],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"F32","shape":[0],"data_offsets":[16,0]}}', d16),
    ("{" + ok + ',"b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}}', d16),
    ("{" + ok + "," + ok + "}", d16),
    ('{"a":{"dtype":"F16","shape":[8],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"I32","shape":[4],"data_offsets":[0,16]}}', d16),
    ('{"a":{"dtype":"BF16","shape":[2,4],"data_offsets":[0,16]},"__metadata__":{"config":"{\\"preset\\":\\"pro3d_tiny\\"}"}}', d16),
    ('{"__metadata__":{"config":{"a":1}}}', b""),
]:
    put("weights", st(h, data))
put("weights", st("{}", hlen=1000))
put("weights", st("{" + ok + "}", d16, trunc=8 + len("{" + ok + "}") + 7))

# ---- configs: the config metadata of bundled goldens (BEVHeight, Pro3D, DINO), presets
seen = set()
for p in glob.glob("tests/golden/*.safetensors"):
    b = read(p)
    n = struct.unpack("<Q", b[:8])[0]
    meta = json.loads(b[8:8 + n]).get("__metadata__", {})
    g = meta.get("graph", "")
    c = meta.get("config", "")
    if c and (g.startswith("bev") or g.startswith("pro3d") or g.startswith("dino")) and g not in seen and len(c) < 4000:
        seen.add(g)
        put("config", c)
    if "preprocess" in meta and "preprocess" not in seen:
        seen.add("preprocess")
        put("config", meta["preprocess"])
for c in ['{"preset":"pro3d_tiny"}', '{"preset":"r50_128x128"}', '{"preset":"pro3d_r101","fusion_mode":"per_prompt"}',
          '{"src_dim":[1080,1920]}', '{"x_bound":[0,1e300,1e-300]}', '{"bev_blocks":[1,1,1,1,1,1,1,1]}']:
    put("config", c)

# ---- calibration: selector byte (0 dair, 1 kitti, 2 kitti + denorm, 3 rope3d), text NUL text
C = "tests/data/calib/"
put("calib", b"\x00" + read(C + "dair_intrinsic.json") + b"\x00" + read(C + "dair_l2c.json"))
put("calib", b"\x00" + read(C + "dair_intrinsic.json") + b"\x00" + read(C + "dair_l2c_strings.json"))
put("calib", b"\x01" + read(C + "kitti_calib.txt"))
put("calib", b"\x02" + read(C + "kitti_calib.txt") + b"\x00" + read(C + "rope3d_denorm.txt"))
put("calib", b"\x03" + read(C + "rope3d_calib.txt") + b"\x00" + read(C + "rope3d_denorm.txt"))

# ---- labels: selector byte (0 KITTI text, 1 DAIR JSON, 2 split JSON), text
E = "tests/data/eval/"
for p in sorted(glob.glob(E + "*/0*.txt"))[:8]:
    put("labels", b"\x00" + read(p)[:1500])
for p in glob.glob(E + "dair_*/label/camera/*.json"):
    put("labels", b"\x01" + read(p)[:3000])
put("labels", b'\x02{"train": ["000000", 3], "val": [], "test": ["000010"]}')

# ---- eval: GT text NUL prediction text (KITTI labels)
for gt in sorted(glob.glob(E + "gt/*.txt")):
    pred = E + "pred/" + os.path.basename(gt)
    if os.path.exists(pred):
        put("eval", read(gt)[:2000] + b"\x00" + read(pred)[:2000])

# ---- prompts: two size bytes, then JSON
for j in [
    {"detections": [{"box": [10, 20, 200, 220], "class_name": "car", "score": 0.9},
                    {"box": [-5, 0, 30, 1e9], "class_id": 2}]},
    [{"box": [0, 0, 1, 1], "class_id": 0}],
    {"detections": []},
    {"detections": [{"box": [5, 5, 4, 4], "class_name": "truck"}]},
]:
    put("prompts", b"\x00\x00" + json.dumps(j).encode())

# ---- images: tiny images in every accepted format
img = np.zeros((6, 9, 3), np.uint8)
img[:, :, 0] = np.arange(9) * 20
img[2:4, :, 1] = 200
for ext in [".png", ".jpg", ".bmp", ".ppm", ".pgm", ".tiff", ".webp"]:
    ok_, buf = cv2.imencode(ext, img if ext != ".pgm" else img[:, :, 0])
    assert ok_, ext
    put("image", buf.tobytes())
put("image", b"P3\n# comment\n2 1\n255\n0 0 0 255 255 255\n")

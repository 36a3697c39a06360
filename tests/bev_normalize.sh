#!/usr/bin/env bash
# BEVHeight normalisation (pro3d/models/bev/preprocess.cpp) against mmcv's imnormalize computed by
# Python's cv2 (cv2.subtract / cv2.multiply of the float32 image with float64 mean and 1/std, as
# mmcv.image.photometric.imnormalize_ does), bit for bit: every value 0..255 in every channel,
# with the network's channel order both ways (bgr_quirk on and off) and a second mean/std set.
# Control: the plain float32 (v - m) * float32(1/std) must differ from cv2 (so the test can fail).
set -u
cli=${P3D_CLI:-build/pro3d}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
# 256 x 3 image: pixel (0, x) holds value x in B, (255 - x) in G, (x * 7) % 256 in R, so every
# value meets every channel (each row is a permutation of 0..255).
$py - "$tmp" <<'PY' || { echo "FAIL writing the input"; exit 1; }
import sys
import cv2
import numpy as np
x = np.arange(256)
rows = [np.stack([x, 255 - x, (x * 7) % 256], -1), np.stack([(x * 7) % 256, x, 255 - x], -1),
        np.stack([255 - x, (x * 7) % 256, x], -1)]
cv2.imwrite(sys.argv[1] + "/img.png", np.stack(rows).astype(np.uint8))  # BGR, 3 rows x 256
PY
run() {  # name, extra flags
    "$cli" preproc bev-normalize --image "$tmp/img.png" --out "$tmp/$1.f32" "${@:2}" || { echo "FAIL engine $1"; fail=$((fail+1)); }
}
run quirk
run rgb --rgb
run other --mean 0.5 100.25 200.125 --std 1.7 33.3 77.77
$py - "$tmp" <<'PY' || fail=$((fail+1))
import sys
import cv2
import numpy as np
tmp = sys.argv[1]
bgr = cv2.imread(tmp + "/img.png")
H, W = bgr.shape[:2]

def mmcv(img_f32, mean, std):  # mmcv.imnormalize_ with float32 mean/std arrays
    img = img_f32.copy()
    m = np.float64(np.asarray(mean, np.float32).reshape(1, -1))
    stdinv = 1 / np.float64(np.asarray(std, np.float32).reshape(1, -1))
    cv2.subtract(img, m, img)
    cv2.multiply(img, stdinv, img)
    return img

M, S = [123.675, 116.28, 103.53], [58.395, 57.12, 57.375]
# bgr_quirk: BEVHeight's to_rgb on an RGB array -> network channel c = BGR channel c
cases = {"quirk": (bgr, M, S), "rgb": (bgr[..., ::-1], M, S),
         "other": (bgr, [0.5, 100.25, 200.125], [1.7, 33.3, 77.77])}
bad = 0
for name, (img, m, s) in cases.items():
    want = mmcv(np.ascontiguousarray(img).astype(np.float32), m, s).transpose(2, 0, 1)
    got = np.fromfile(f"{tmp}/{name}.f32", np.float32).reshape(3, H, W)
    nd = int((want.view(np.uint32) != got.view(np.uint32)).sum())
    if nd:
        bad += 1
        print(f"FAIL {name}: {nd} of {want.size} values differ from cv2 (bitwise)")
    else:
        print(f"{name}: {want.size} values (all 256 x 3 value/channel pairs) bit-identical to cv2")
# control: the old float32 formula differs from cv2 on the default mean/std
img = bgr.astype(np.float32)
plain = (img - np.float32(M)) * (1 / np.float64(np.float32(S))).astype(np.float32)
nd = int((plain.transpose(2, 0, 1) != mmcv(img, M, S).transpose(2, 0, 1)).sum())
if nd == 0:
    bad += 1
    print("FAIL control: float32 (v - m) * s equals cv2 everywhere (the test cannot fail)")
else:
    print(f"control: float32 (v - m) * s differs from cv2 on {nd} of {img.size} values")
sys.exit(1 if bad else 0)
PY
if [ $fail = 0 ]; then echo "bev_normalize: ok"; else echo "bev_normalize: $fail failure(s)"; fi
exit $((fail > 0))

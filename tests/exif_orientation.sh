#!/usr/bin/env bash
# EXIF orientation: a 60x40 JPEG tagged Orientation=6 (written with PIL) must decode as stored,
# 60x40, with both engine readers (BEVHeight's read_image_bgr, DINO's read_image_quiet) as PIL's
# Image.open(...).convert("RGB") does, with the same pixels as PIL's decoder; and as 40x60 (rotated
# 90 degrees clockwise, as cv::imread applies the tag) with --exif-rotate. The detect2d path
# (engine and reference) is in tests/dino_export.sh.
set -u
cli=${P3D_CLI:-build/pro3d}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
$py - "$tmp" <<'PY' || { echo "FAIL writing the tagged JPEG"; exit 1; }
import sys
import numpy as np
from PIL import Image
yy, xx = np.mgrid[0:40, 0:60]
img = np.stack([xx * 4, yy * 6, (xx + yy) * 2], -1).astype(np.uint8)  # asymmetric: rotation shows
im = Image.fromarray(img)
exif = Image.Exif()
exif[0x0112] = 6  # Orientation: rotate 90 CW to display
im.save(sys.argv[1] + "/tagged.jpg", quality=95, exif=exif)
chk = Image.open(sys.argv[1] + "/tagged.jpg")
assert chk.size == (60, 40) and chk.getexif().get(0x0112) == 6, "PIL did not write the tag"
PY
for r in bev dino; do
    "$cli" preproc decode --reader $r --image "$tmp/tagged.jpg" --out "$tmp/$r.png" || { echo "FAIL decode $r"; fail=$((fail+1)); }
    "$cli" preproc decode --reader $r --image "$tmp/tagged.jpg" --exif-rotate --out "$tmp/${r}_rot.png" \
        || { echo "FAIL decode $r --exif-rotate"; fail=$((fail+1)); }
done
$py - "$tmp" <<'PY' || fail=$((fail+1))
import sys
import numpy as np
from PIL import Image
t = sys.argv[1]
pil = np.asarray(Image.open(t + "/tagged.jpg").convert("RGB"))
bad = 0
for r in ("bev", "dino"):
    a = np.asarray(Image.open(f"{t}/{r}.png"))        # the engine wrote BGR -> PNG -> RGB here
    b = np.asarray(Image.open(f"{t}/{r}_rot.png"))
    if a.shape != (40, 60, 3):
        print(f"FAIL {r}: decoded {a.shape[1]}x{a.shape[0]}, want 60x40 (pixels as stored)"); bad += 1
    elif not np.array_equal(a, pil):
        d = np.abs(a.astype(int) - pil.astype(int))
        print(f"FAIL {r}: pixels differ from PIL's decode (max {d.max()}, {int((d > 0).sum())} values)"); bad += 1
    if b.shape != (60, 40, 3):
        print(f"FAIL {r} --exif-rotate: decoded {b.shape[1]}x{b.shape[0]}, want 40x60"); bad += 1
    elif not np.array_equal(b, np.rot90(a, -1)):
        print(f"FAIL {r} --exif-rotate: not the stored image rotated 90 degrees clockwise"); bad += 1
print("exif: 60x40 as stored (== PIL), 40x60 rotated with --exif-rotate" if not bad else f"exif: {bad} failure(s)")
sys.exit(1 if bad else 0)
PY
exit $((fail > 0))

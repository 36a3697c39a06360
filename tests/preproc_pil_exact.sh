#!/usr/bin/env bash
# The engine's Pillow resize (pro3d/models/data/pil_resize.h) against Pillow itself, byte for
# byte: random RGB images of many sizes, down- and up-scaled (each axis separately, extreme
# factors, 1-pixel outputs, one axis unchanged), with Image.BILINEAR (DINO) and Image.BICUBIC
# (BEVHeight), through the hidden `pro3d preproc resize`. Control: cv::resize INTER_LINEAR must
# differ from Pillow's bilinear on a downscale (so the comparison can fail).
set -u
cli=${P3D_CLI:-build/pro3d}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0

# cases: in_w in_h out_w out_h
cases="64 48 32 24
640 480 23 17
800 600 1333 800
97 61 800 533
31 17 800 1333
1000 7 7 1000
1920 1080 1536 864
1333 800 1333 800
333 250 333 125
250 333 125 333
5 5 1 1
3 200 1 17
2 2 999 3
451 257 450 258
1200 900 800 600
120 80 1067 800"
echo "$cases" > "$tmp/cases.txt"
$py - "$tmp" <<'PY' || { echo "FAIL writing the inputs"; exit 1; }
import sys
import numpy as np
from PIL import Image
tmp = sys.argv[1]
rng = np.random.default_rng(20)
for i, line in enumerate(open(f"{tmp}/cases.txt")):
    iw, ih, ow, oh = map(int, line.split())
    # noise over smooth shading: every value range, hard and soft edges
    yy, xx = np.mgrid[0:ih, 0:iw]
    base = 128 + 100 * np.sin(xx / 7.0 + i) * np.cos(yy / 5.0)
    img = np.clip(base[..., None] + rng.normal(0, 60, (ih, iw, 3)), 0, 255).astype(np.uint8)
    img[rng.random((ih, iw)) < 0.05] = 255
    Image.fromarray(img).save(f"{tmp}/in{i}.png")
    for name, f in (("pil_bilinear", Image.BILINEAR), ("pil_bicubic", Image.BICUBIC)):
        Image.fromarray(img).resize((ow, oh), f).save(f"{tmp}/ref{i}_{name}.png")
PY
i=0
n=0
while read -r iw ih ow oh; do
    for f in pil_bilinear pil_bicubic; do
        if ! "$cli" preproc resize --image "$tmp/in$i.png" --size "$ow" "$oh" --filter "$f" --out "$tmp/eng${i}_$f.png"; then
            echo "FAIL pro3d preproc resize $iw x $ih -> $ow x $oh ($f)"; fail=$((fail+1))
        fi
        n=$((n+1))
    done
    i=$((i+1))
done < "$tmp/cases.txt"
"$cli" preproc resize --image "$tmp/in0.png" --size 32 24 --filter cv_linear --out "$tmp/cv0.png" || fail=$((fail+1))
$py - "$tmp" "$i" <<'PY' || fail=$((fail+1))
import sys
import numpy as np
from PIL import Image
tmp, n = sys.argv[1], int(sys.argv[2])
bad = 0
for i in range(n):
    for f in ("pil_bilinear", "pil_bicubic"):
        a = np.asarray(Image.open(f"{tmp}/ref{i}_{f}.png"))
        try:
            b = np.asarray(Image.open(f"{tmp}/eng{i}_{f}.png"))
        except OSError:
            continue  # already reported
        if a.shape != b.shape or not np.array_equal(a, b):
            d = np.abs(a.astype(int) - b.astype(int)).max() if a.shape == b.shape else "shape"
            print(f"FAIL case {i} {f}: engine != Pillow (max diff {d}, {a.shape} vs {b.shape})")
            bad += 1
cv = np.asarray(Image.open(f"{tmp}/cv0.png"))
ref = np.asarray(Image.open(f"{tmp}/ref0_pil_bilinear.png"))
if np.array_equal(cv, ref):
    print("FAIL control: cv_linear equals Pillow bilinear on a 2x downscale (the comparison cannot fail)")
    bad += 1
else:
    print(f"control: cv_linear differs from Pillow bilinear on {int((cv != ref).sum())} of {cv.size} values")
print(f"{2 * n - bad} of {2 * n} resizes byte-identical to Pillow {Image.__version__}")
sys.exit(1 if bad else 0)
PY
if [ $fail = 0 ]; then echo "preproc_pil_exact: ok ($n resizes)"; else echo "preproc_pil_exact: $fail failure(s)"; fi
exit $((fail > 0))

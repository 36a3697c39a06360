#!/usr/bin/env bash
# The paper's ablation rows on held-out SynRoad frames, scored by `pro3d eval` on the engine's
# output, each 3D row also run by the reference pipeline (reference/ref_detect.py) on the same
# frames and prompts to compare the engine's AP with the reference's (docs/models.md "Ablation"):
# reference/parity.py, the largest |AP engine - reference| over the 18 3D / BEV values, raw and with
# the lines within 1e-3 above the 0.3 label cut removed from both sides ("banded").
# usage: scripts/ablation.sh PRO3D_BINARY DEMO_DIR      (DEMO_DIR: a finished scripts/demo.sh run:
#        its frames, priors and Pro3D predictions are reused). Writes DEMO_DIR/ablation/ and
#        prints one table: rows x (3D and BEV AP R40 moderate, loose set, per class) + night rows.
# The rows of the models that are not bundled (scripts/train_ablation.sh) are added when their
# files are in ABLATION_MODELS (default data/ablation_models): bev_tiny_fg, bev_tiny_prior,
# pro3d_tiny_pp, pro3d_tiny_noprior (.safetensors); their prompts are the DINO-tiny detection files.
# ABLATION_KEEP=1: keep DEMO_DIR/ablation from an earlier run and run only the rows it does not
# hold yet (a row is done when its marker done_<row> exists), e.g. after training another model.
set -euo pipefail
P=$(realpath "${1:?usage: ablation.sh PRO3D_BINARY DEMO_DIR}")
DEMO=$(realpath "${2:?usage: ablation.sh PRO3D_BINARY DEMO_DIR}")
SRC=$(cd "$(dirname "$0")/.." && pwd)
W=$SRC/pro3d/weights
M=${ABLATION_MODELS:-$SRC/data/ablation_models}
A=$DEMO/ablation
PY=(env PYTHONPATH="$SRC/reference" /usr/bin/python3)
[ "${ABLATION_KEEP:-0}" = 1 ] || rm -rf "$A"
mkdir -p "$A"/{dets,gtp,lists_det,lists_gt}
CAMS=10
# row NAME [MODEL]: whether row NAME still has to run (and its model file, if named, exists)
row() { [ ! -f "$A/done_$1" ] && { [ $# -lt 2 ] || [ -f "$2" ]; }; }
if [ ! -f "$A/done_inputs" ]; then
rm -f "$A"/lists_det/* "$A"/lists_gt/*

# 2D detections (the Pro3D run's prompts, as files) and GT prompts per frame
for f in "$DEMO"/data/image/*.jpg; do
    s=$(basename "$f" .jpg)
    "$P" detect2d --weights "$W/dino_tiny.safetensors" --image "$f" --score-thresh 0.3 --out "$A/dets/$s.json" >/dev/null
done
"${PY[@]}" - "$DEMO/data" "$A/gtp" <<'PY'
import glob, json, os, sys
root, out = sys.argv[1:]
for f in sorted(glob.glob(os.path.join(root, "label/camera/*.json"))):
    d = []
    for o in json.load(open(f)):
        b = [float(o["2d_box"][k]) for k in ("xmin", "ymin", "xmax", "ymax")]
        b = [max(b[0], 0.0), max(b[1], 0.0), min(b[2], 1920.0), min(b[3], 1080.0)]
        if b[2] > b[0] and b[3] > b[1]:
            d.append({"box": b, "class_name": o["type"].lower(), "score": 1.0})
    json.dump({"detections": d}, open(os.path.join(out, os.path.basename(f)), "w"))
PY
for f in "$DEMO"/data/image/*.jpg; do
    s=$(basename "$f" .jpg)
    k=$(printf '%02d' $((10#$s % CAMS)))
    c="$DEMO/data/calib/camera_intrinsic/$s.json,$DEMO/data/calib/virtuallidar_to_camera/$s.json"
    echo "$f $c $A/dets/$s.json" >>"$A/lists_det/cam$k.txt"
    echo "$f $c $A/gtp/$s.json" >>"$A/lists_gt/cam$k.txt"
done

# the engine Pro3D run's own prompts (its JSON "prompts"): the reference's 3D side takes them, so
# the parity column compares the 3D pipelines (DINO detections at the 0.3 cut may differ between
# runtimes, and in joint fusion one prompt more or less changes every box of the frame)
mkdir -p "$A/lists_eng"
for l in "$A"/lists_det/cam*.txt; do
    while read -r img cal _; do echo "$img $cal $DEMO/pred/$(basename "$img" .jpg).json"; done <"$l" >"$A/lists_eng/$(basename "$l")"
done
touch "$A/done_inputs"
fi

# row name -> engine prediction folder and reference prediction folder
run_rows() {
    local l k r todo=()
    # the optional rows to run, fixed now (a model file that appears later waits for the next run)
    for r in bev_fg:bev_tiny_fg bev_prior:bev_tiny_prior pro3d_pp:pro3d_tiny_pp pro3d_noprior:pro3d_tiny_noprior; do
        if row "${r%%:*}" "$M/${r##*:}.safetensors"; then todo+=("${r%%:*}"); fi
    done
    want() { [[ " ${todo[*]} " == *" $1 "* ]]; }
    for l in "$A"/lists_det/cam*.txt; do
        k=$(basename "$l" .txt)
        pri=(--prior "$DEMO/prior/${k}_day.png" --prior-night "$DEMO/prior/${k}_night.png")
        if row projprior; then
            "$P" detect --baseline proj-prior --list "$l" --out "$A/e_projprior" -q >/dev/null
        fi
        if row bev; then
            "$P" detect --weights "$W/bev_tiny.safetensors" --list <(cut -d' ' -f1,2 "$l") --out "$A/e_bev" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$W/bev_tiny.safetensors" --list <(cut -d' ' -f1,2 "$l") \
                --out "$A/r_bev"
        fi
        if row pro3d; then
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$W/pro3d_tiny.safetensors" "${pri[@]}" \
                --list "$A/lists_eng/$k.txt" --out "$A/r_pro3d"
        fi
        if row pro3d_gt; then
            "$P" detect --weights "$W/pro3d_tiny.safetensors" "${pri[@]}" --list "$A/lists_gt/$k.txt" --out "$A/e_pro3d_gt" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$W/pro3d_tiny.safetensors" "${pri[@]}" \
                --list "$A/lists_gt/$k.txt" --out "$A/r_pro3d_gt"
        fi
        # the rows of scripts/train_ablation.sh's models, when present
        if want bev_fg; then
            "$P" detect --weights "$M/bev_tiny_fg.safetensors" --list <(cut -d' ' -f1,2 "$l") --out "$A/e_bev_fg" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$M/bev_tiny_fg.safetensors" --list <(cut -d' ' -f1,2 "$l") \
                --out "$A/r_bev_fg"
        fi
        if want bev_prior; then
            "$P" detect --weights "$M/bev_tiny_prior.safetensors" "${pri[@]}" --list <(cut -d' ' -f1,2 "$l") --out "$A/e_bev_prior" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$M/bev_tiny_prior.safetensors" "${pri[@]}" \
                --list <(cut -d' ' -f1,2 "$l") --out "$A/r_bev_prior"
        fi
        if want pro3d_pp; then
            "$P" detect --weights "$M/pro3d_tiny_pp.safetensors" "${pri[@]}" --list "$l" --out "$A/e_pro3d_pp" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$M/pro3d_tiny_pp.safetensors" "${pri[@]}" --list "$l" \
                --out "$A/r_pro3d_pp"
        fi
        if want pro3d_noprior; then
            "$P" detect --weights "$M/pro3d_tiny_noprior.safetensors" --list "$l" --out "$A/e_pro3d_noprior" -q >/dev/null
            "${PY[@]}" "$SRC/reference/ref_detect.py" --weights "$M/pro3d_tiny_noprior.safetensors" --list "$l" \
                --out "$A/r_pro3d_noprior"
        fi
    done
    mkdir -p "$A/e_pro3d"
    cp "$DEMO"/pred/*.txt "$A/e_pro3d/"
    # the rows that ran are done (an interrupted run leaves no marker: its rows run again)
    for r in projprior bev pro3d pro3d_gt "${todo[@]}"; do touch "$A/done_$r"; done
}
run_rows
"${PY[@]}" - "$P" "$DEMO" "$A" "$SRC" <<'PY'
import json, os, subprocess, sys, tempfile
P, demo, A, src = sys.argv[1:]
info = json.load(open(os.path.join(demo, "data/data_info.json")))
night = {os.path.basename(e["image_path"])[:-4] for e in info if e["night"]}
def ev(pred, subset=None):
    d = pred
    if subset is not None:
        d = tempfile.mkdtemp(dir=A)
        for f in os.listdir(pred):
            if f.endswith(".txt") and f[:-4] in subset:
                os.symlink(os.path.join(pred, f), os.path.join(d, f))
    js = os.path.join(A, "m_%s_%s.json" % (os.path.basename(pred), "night" if subset else "all"))
    subprocess.run([P, "eval", "--gt", os.path.join(demo, "data"), "--pred", d, "--json", js, "-q"], check=True,
                   capture_output=True)
    return json.load(open(js))
rows = [("proj. w/ class prior (DINO-tiny prompts)", "e_projprior", None),
        ("BEVHeight-tiny (appearance grouping)", "e_bev", "r_bev"),
        ("Pro3D-tiny + scene prior, DINO-tiny prompts, joint", "e_pro3d", "r_pro3d"),
        ("Pro3D-tiny + scene prior, ground-truth prompts", "e_pro3d_gt", "r_pro3d_gt"),
        ("BEVHeight-tiny (functionality grouping)", "e_bev_fg", "r_bev_fg"),
        ("BEVHeight-tiny + scene prior", "e_bev_prior", "r_bev_prior"),
        ("Pro3D-tiny + scene prior, DINO-tiny prompts, per-prompt", "e_pro3d_pp", "r_pro3d_pp"),
        ("Pro3D-tiny, no prior, DINO-tiny prompts, joint", "e_pro3d_noprior", "r_pro3d_noprior")]
rows = [r for r in rows if os.path.isdir(os.path.join(A, r[1]))]
cls = ("Car", "Pedestrian", "Cyclist")
print("| row | frames | " + " | ".join(f"{c} 3D" for c in cls) + " | " + " | ".join(f"{c} BEV" for c in cls) + " | engine - reference (max; raw / banded) |")
print("|---|---|" + "---|" * 7)
out = {}
for name, e, r in rows:
    for sub in (None, night):
        m = ev(os.path.join(A, e), sub)
        vals = [m[f"KITTI/{c}_{k}_moderate_loose"] for k in ("3D", "BEV") for c in cls]
        diff = "-"
        if r:  # reference/parity.py: raw and cut-banded max |AP engine - reference| over the 18 values
            js = os.path.join(A, "parity_%s_%s.json" % (r, "night" if sub else "all"))
            ids = sorted(f[:-4] for f in os.listdir(os.path.join(A, e)) if f.endswith(".txt") and (sub is None or f[:-4] in sub))
            subprocess.run([sys.executable, os.path.join(src, "reference/parity.py"), "--cli", P, "--gt",
                            os.path.join(demo, "data"), "--eng", os.path.join(A, e), "--ref", os.path.join(A, r),
                            "--frames", ",".join(ids), "--json", js], check=True, capture_output=True)
            pj = json.load(open(js))
            diff = "%.4f / %.4f (%d lone, %d at the cut)" % (pj["max_diff_raw"], pj["max_diff_banded"], len(pj["lone"]),
                                                          len(pj["at_cut"]))
        label = name + (" (night)" if sub else "")
        out[label] = dict(zip([f"{c}_{k}" for k in ("3D", "BEV") for c in cls], vals), parity=diff)
        print(f"| {label} | {'night' if sub else 'all'} | " + " | ".join("%.2f" % v for v in vals) + f" | {diff} |")
json.dump(out, open(os.path.join(A, "table.json"), "w"), indent=1)
PY

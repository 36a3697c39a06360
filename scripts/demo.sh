#!/usr/bin/env bash
# The bundled models on held-out SynRoad frames, through the public CLI only (scripts/main.sh runs
# it after the build; docs/models.md):
#   1. render frames never used in training: cameras 0-7 are the training cameras (seed 1),
#      cameras 8-9 were never seen; DAIR-V2X-I size 1920x1080, a quarter at night;
#   2. build each camera's day and night scene priors from other frames of it (its "history", day
#      and night frames rendered apart), objects masked by the bundled DINO-tiny (pro3d prior --detector);
#   3. run Pro3D-tiny prompted by DINO-tiny on every frame (pro3d detect --detector2d, the day or
#      night prior per frame), KITTI labels + JSON;
#   4. draw the 3D boxes (image + BEV, GT green, predictions red) for the first frame of each camera;
#   5. print the AP tables of pro3d eval: all frames, the training cameras, the unseen cameras.
# usage: scripts/demo.sh PRO3D_BINARY OUT_DIR      (env: P3D_DEMO_FRAMES, default 100; P3D_DEMO_HISTORY,
#        frames per camera and time of day for the priors, default 12; P3D_DEMO_THREADS, default all cores)
set -euo pipefail
P=$(realpath "${1:?usage: demo.sh PRO3D_BINARY OUT_DIR}")
OUT=${2:?usage: demo.sh PRO3D_BINARY OUT_DIR}
SRC=$(cd "$(dirname "$0")/.." && pwd)
W=$SRC/pro3d/weights
FRAMES=${P3D_DEMO_FRAMES:-100}
HIST=${P3D_DEMO_HISTORY:-12}
CAMS=10       # 0-7 seen in training (pro3d synth --cameras 8 --seed 1), 8-9 unseen
SEEN=8
TH=()
[ -n "${P3D_DEMO_THREADS:-}" ] && TH=(--threads "$P3D_DEMO_THREADS")
for m in pro3d_tiny dino_tiny; do
    [ -f "$W/$m.safetensors" ] || { echo "demo: $W/$m.safetensors: bundled model missing" >&2; exit 2; }
done
rm -rf "$OUT"
mkdir -p "$OUT"/{prior,pred,lists,overlays}
OUT=$(realpath "$OUT")  # list files hold absolute paths
t0=$(date +%s)

echo "== 1. held-out SynRoad frames ($FRAMES at 1920x1080; cameras 0-$((SEEN - 1)) seen in training, $SEEN-$((CAMS - 1)) unseen)"
"$P" synth --out "$OUT/data" --cameras $CAMS --frames "$FRAMES" --first 500000 --seed 1 --size 1920x1080 --val 0 -q "${TH[@]}"
"$P" synth --out "$OUT/history_day" --cameras $CAMS --frames $((CAMS * HIST)) --first 600000 --seed 1 \
    --size 1920x1080 --night 0 --val 0 -q "${TH[@]}" >/dev/null
"$P" synth --out "$OUT/history_night" --cameras $CAMS --frames $((CAMS * HIST)) --first 700000 --seed 1 \
    --size 1920x1080 --night 1 --val 0 -q "${TH[@]}" >/dev/null

echo "== 2. scene priors (DINO-tiny masks, $HIST frames per camera and time of day)"
for tod in day night; do
    for f in "$OUT/history_$tod"/image/*.jpg; do
        s=$(basename "$f" .jpg)
        k=$(printf '%02d' $((10#$s % CAMS)))
        mkdir -p "$OUT/history_$tod/cam$k"
        ln -s "$(realpath "$f")" "$OUT/history_$tod/cam$k/$s.jpg"
    done
    for d in "$OUT/history_$tod"/cam*; do
        "$P" prior --frames "$d" --detector "$W/dino_tiny.safetensors" --out "$OUT/prior/$(basename "$d")_$tod.png" \
            "${TH[@]}" | sed 's/^/   /'
    done
done

echo "== 3. Pro3D-tiny prompted by DINO-tiny on every frame"
for f in "$OUT"/data/image/*.jpg; do
    s=$(basename "$f" .jpg)
    k=$(printf '%02d' $((10#$s % CAMS)))
    echo "$f $OUT/data/calib/camera_intrinsic/$s.json,$OUT/data/calib/virtuallidar_to_camera/$s.json" >>"$OUT/lists/cam$k.txt"
done
for l in "$OUT"/lists/cam*.txt; do
    k=$(basename "$l" .txt)
    echo "-- $k: $(wc -l <"$l") frames"
    "$P" detect --weights "$W/pro3d_tiny.safetensors" --detector2d "$W/dino_tiny.safetensors" \
        --prior "$OUT/prior/${k}_day.png" --prior-night "$OUT/prior/${k}_night.png" --list "$l" --out "$OUT/pred" -q "${TH[@]}"
done

echo "== 4. overlays (first frame of each camera)"
for l in "$OUT"/lists/cam*.txt; do
    read -r img calib _ <"$l"
    s=$(basename "$img" .jpg)
    "$P" draw --image "$img" --calib "$calib" --labels "$OUT/data/label/camera/$s.json" --pred "$OUT/pred/$s.json" \
        --out "$OUT/overlays/$s.jpg"
done
ls "$OUT"/overlays

echo "== 5. AP (pro3d eval, KITTI R40 as BEVHeight on DAIR-V2X-I)"
mkdir -p "$OUT/pred_seen" "$OUT/pred_unseen"
for f in "$OUT"/pred/*.txt; do
    s=$(basename "$f" .txt)
    if [ $((10#$s % CAMS)) -lt $SEEN ]; then ln -s "$(realpath "$f")" "$OUT/pred_seen/"; else ln -s "$(realpath "$f")" "$OUT/pred_unseen/"; fi
done
for part in pred pred_seen pred_unseen; do
    case $part in pred) what="all $FRAMES frames" ;; pred_seen) what="training cameras" ;; *) what="unseen cameras" ;; esac
    echo "-- $what ($(ls "$OUT/$part"/*.txt | wc -l) frames)"
    "$P" eval --gt "$OUT/data" --pred "$OUT/$part" --json "$OUT/metrics_$part.json" -q | tail -n +3
    "$P" eval --gt "$OUT/data" --pred "$OUT/$part" --metric bev -q | tail -n +3
done
echo "demo: outputs in $OUT (pred/ labels + JSON, overlays/, prior/, metrics_pred*.json) in $(($(date +%s) - t0)) s"

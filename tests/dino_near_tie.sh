#!/usr/bin/env bash
# The DINO golden near-tie rule (docs/dino.md, pro3d/tools/golden/golden_dino.cpp). At this
# config / size / seed the reference's two-stage top-k has scores within ~1e-6 of each other and
# the engine's own order differs from the reference's there (found by scanning seeds):
#   1. `pro3d golden --no-tie-align` fails on topk_idx and on decoder outputs, while the encoder
#      (memory, enc_class_max) passes: the failure is the near-tie alone;
#   2. `pro3d golden` (the rule) passes and notes how many slots it re-ordered;
#   3. real errors still fail with the rule: one decoder weight perturbed (tgt_embed), and one
#      encoder-head weight perturbed (enc_out_class_embed: scores change, the selection with them).
set -u
cli=${P3D_CLI:-build/pro3d}
src=${P3D_SOURCE_DIR:-.}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
bad() { echo "FAIL $*"; fail=$((fail+1)); }
# Seeds whose engine order differs from the reference's by near-ties on the AVX-512 build (seed 9:
# one swap, gap 3.6e-7; 1 and 5: several). Another ISA sums in another order, so the first seed
# that shows the effect is used; none showing it is a failure (the rule would be untested).
found=""
for SEED in 9 1 5; do
    $py "$src/reference/make_golden.py" --graph dino --config '{"num_queries": 300, "num_select": 30}' \
        --input-shape 1,3,64,416 --seed $SEED --out "$tmp/g.safetensors" >/dev/null || { bad "make_golden"; exit 1; }
    "$cli" golden --no-tie-align "$tmp/g.safetensors" > "$tmp/noalign.txt"; rc=$?
    # the failure must be the near-tie alone: topk_idx and decoder outputs fail, the encoder passes
    if [ $rc = 1 ] && grep -qE "^  topk_idx .*FAIL" "$tmp/noalign.txt" \
        && grep -qE "^  (pred_logits|pred_boxes|dec[0-9]+_hs) .*FAIL" "$tmp/noalign.txt" \
        && grep -qE "^  memory .*PASS" "$tmp/noalign.txt" && grep -qE "^  enc_class_max .*PASS" "$tmp/noalign.txt"; then
        found=$SEED; break
    fi
done
[ -n "$found" ] || { bad "no seed of 9 1 5 gives a near-tie-only failure with --no-tie-align"; cat "$tmp/noalign.txt"; exit 1; }
echo "seed $found: --no-tie-align fails on topk_idx and the decoder, the encoder passes"

"$cli" golden "$tmp/g.safetensors" > "$tmp/align.txt"; rc=$?
[ $rc = 0 ] || { bad "with the near-tie rule: exit $rc, want 0"; cat "$tmp/align.txt"; }
grep -q "note: top-k: [1-9][0-9]* of 300 slots re-ordered" "$tmp/align.txt" || bad "no re-ordering note: $(grep note "$tmp/align.txt")"

perturb() {  # perturb TENSOR EXPR OUT
PYTHONPATH="$src/reference" $py - "$tmp/g.safetensors" "$3" "$1" "$2" <<'PY'
import sys
import numpy as np
from p3d_ref import st
t, m = st.load(sys.argv[1])
w = np.array(t[sys.argv[3]], dtype=np.float32)
exec(sys.argv[4])
t[sys.argv[3]] = w
st.save(sys.argv[2], t, m)
PY
}
perturb transformer.tgt_embed.weight "w[0] += 0.05" "$tmp/bad_dec.safetensors"
perturb transformer.enc_out_class_embed.weight "w *= 1.01" "$tmp/bad_enc.safetensors"
for b in bad_dec bad_enc; do
    "$cli" golden "$tmp/$b.safetensors" > "$tmp/$b.txt"; rc=$?
    [ $rc = 1 ] || { bad "$b: a perturbed weight passed with the near-tie rule (exit $rc)"; cat "$tmp/$b.txt"; }
done
grep -qE "^  enc_class_max .*FAIL" "$tmp/bad_enc.txt" || bad "bad_enc: enc_class_max did not fail"
grep -qE "^  (pred_logits|pred_boxes) .*FAIL" "$tmp/bad_dec.txt" || bad "bad_dec: decoder outputs did not fail"
if [ $fail = 0 ]; then echo "dino_near_tie: ok (seed $found, $(grep -o 'note: top-k: [0-9]* of 300 slots re-ordered' "$tmp/align.txt"))"; fi
exit $((fail > 0))

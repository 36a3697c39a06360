#!/bin/bash
# Samples a command with perf and lists its hottest functions with the share of each one's
# samples that fall on vector moves to or from the stack (zmm / ymm spills: accumulators the
# compiler keeps in memory, or registers saved around an out-of-line call) and the calls inside
# it. A kernel whose inner loop spills shows tens of percent here (mha_f32's P.V accumulators
# did: 35 %); a clean micro-kernel shows 0.
#   bash scripts/spill_scan.sh [-n TOP] [-f FREQ] -- COMMAND [ARGS...]
# Needs perf (Debian linux-perf) and a kernel that lets this user sample (perf_event_paranoid).
set -euo pipefail
top=25
freq=3000
while [ $# -gt 0 ]; do
    case "$1" in
        -n) top="$2"; shift 2 ;;
        -f) freq="$2"; shift 2 ;;
        --) shift; break ;;
        *) echo "spill_scan.sh: unknown option '$1' (usage: spill_scan.sh [-n TOP] [-f FREQ] -- COMMAND...)" >&2; exit 2 ;;
    esac
done
[ $# -gt 0 ] || { echo "spill_scan.sh: no command given (usage: spill_scan.sh [-n TOP] [-f FREQ] -- COMMAND...)" >&2; exit 2; }
[[ "$top" =~ ^[0-9]+$ && "$freq" =~ ^[0-9]+$ ]] || { echo "spill_scan.sh: -n and -f take positive integers" >&2; exit 2; }
command -v perf > /dev/null || { echo "spill_scan.sh: perf is not installed (apt-get install linux-perf)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
perf record -q -o "$work/perf.data" -F "$freq" -- "$@" > "$work/out.txt" 2>&1 ||
    { echo "spill_scan.sh: the command or perf failed; its output follows" >&2; cat "$work/out.txt" >&2; exit 2; }
# "  12.34%  [.] symbol   -   -" -> "12.34%<TAB>symbol"
perf report -i "$work/perf.data" --no-children --sort symbol 2> /dev/null |
    grep -E '^ +[0-9]+\.[0-9]+%' | sed -E 's/^ +([0-9.]+%) +\[.\] /\1\t/; s/ +- +- *$//; s/ +$//' |
    head -n "$top" > "$work/hot.tsv" || true
printf '%8s %8s %6s  %s\n' "samples" "spill%" "calls" "function"
while IFS=$'\t' read -r pct sym; do
    asm=$(perf annotate -i "$work/perf.data" --stdio -s "$sym" 2> /dev/null < /dev/null | grep -E '^ +[0-9]+\.[0-9]+ :' || true)
    spill=$(echo "$asm" | { grep -E 'vmov[a-z0-9]* +(%[yz]mm[0-9]+,-?0x[0-9a-f]+\(%r[sb]p\)|-?0x[0-9a-f]+\(%r[sb]p\),%[yz]mm[0-9]+)' || true; } |
        awk '{s += $1} END {printf "%.1f", s + 0}')
    calls=$(echo "$asm" | grep -cE ':\s+call' || true)
    printf '%8s %8s %6s  %s\n' "$pct" "$spill" "$calls" "${sym:0:140}"
done < "$work/hot.tsv"

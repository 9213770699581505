#!/usr/bin/env bash
# Compares each criterion benchmark of bench/ (one block each: the plant
# step, the closed-loop tick, the estimator, the controller, the link MAC)
# between a given commit (A) and the working tree as it is (B), and prints
# the ratio B/A of each block's time per iteration: below 1 the working tree is
# faster, above 1 slower. The two builds run in turn, A B A B ..., so the
# machine's other work weighs on both alike; the figures are ratios, never
# times, so they can be compared across machines and loads.
#
#   scripts/bench-compare.sh [--rounds N] [--time S] [--filter REGEX] [--new-benches] COMMIT
#
#   COMMIT         what to compare against (a hash, a branch, HEAD~3, main)
#   --rounds N     A/B pairs per block (default 5); the ratio printed is the
#                  median of the N pairs', with their smallest and largest
#   --time S       criterion's measurement time per run, s (default 1)
#   --filter RE    only the blocks whose name matches RE (grep -E)
#   --new-benches  build COMMIT with the working tree's bench/ (its benches
#                  and manifest) instead of its own, so that a benchmark
#                  added since is measured on the old code too (where it
#                  compiles against it)
#
# COMMIT is checked out in a git worktree under target/bench-compare/ (kept
# for the next run, with its own target/ inside: cargo names a workspace's
# artifacts alike in every checkout, so the two builds cannot share one;
# `git worktree remove` it to clean up). Both are built with
# `cargo bench -p cabletwin-bench --no-run`, under the shared cargo lock
# (/tmp/cargo.lock) like every build here. Exit status 0; a block missing
# on one side is listed, not compared.
set -euo pipefail

rounds=5
meas=1
filter=.
new_benches=
commit=
while [ $# -gt 0 ]; do
    case "$1" in
        --rounds) rounds=$2; shift 2 ;;
        --time) meas=$2; shift 2 ;;
        --filter) filter=$2; shift 2 ;;
        --new-benches) new_benches=1; shift ;;
        -h|--help) sed -n '2,/^set -e/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        -*) echo "bench-compare: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) [ -z "$commit" ] || { echo "bench-compare: one commit only, got $commit and $1" >&2; exit 2; }
           commit=$1; shift ;;
    esac
done
[ -n "$commit" ] || { echo "bench-compare: which commit to compare with? (see --help)" >&2; exit 2; }
case "$rounds" in ''|*[!0-9]*|0) echo "bench-compare: --rounds must be a whole number >= 1, got $rounds" >&2; exit 2 ;; esac

root=$(git rev-parse --show-toplevel)
cd "$root"
base=$(git rev-parse --verify --quiet "$commit^{commit}") \
    || { echo "bench-compare: $commit is not a commit of this repository" >&2; exit 2; }
short=$(git rev-parse --short "$base")
wt=$root/target/bench-compare/$short
if [ ! -e "$wt/.git" ]; then
    mkdir -p "$root/target/bench-compare"
    git worktree add --detach --quiet "$wt" "$base"
fi
# The commit's own bench/, or the working tree's (--new-benches).
git -C "$wt" checkout --quiet -- bench
git -C "$wt" clean --quiet -fd -- bench
if [ -n "$new_benches" ]; then
    cp "$root/bench/Cargo.toml" "$root/bench/lib.rs" "$wt/bench/"
    cp "$root"/bench/benches/*.rs "$wt/bench/benches/"
fi

# Builds the benches of the checkout $1 into its own target/; prints
# "name path" for each bench executable.
build() {
    (cd "$1" && CARGO_TARGET_DIR=$1/target flock -o /tmp/cargo.lock \
        cargo bench -p cabletwin-bench --no-run --message-format=json 2>/dev/null) |
        python3 -c '
import json, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and "bench" in m["target"]["kind"] and m.get("executable"):
        print(m["target"]["name"], m["executable"])'
}

echo "building the benches of $short (A) and of the working tree (B) ..." >&2
a_bins=$(build "$wt") || { echo "bench-compare: the benches of $short do not build" >&2; exit 1; }
b_bins=$(build "$root") || { echo "bench-compare: the working tree's benches do not build" >&2; exit 1; }
[ -n "$a_bins" ] || { echo "bench-compare: $short has no benches in cabletwin-bench" >&2; exit 1; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# Time (ns) of one iteration in one criterion run of benchmark $2 of
# executable $1: the fastest of its samples (each the mean over many
# iterations). On a machine shared with other work the slow samples are
# the ones the others' load fell on; the fastest is the block's own cost.
run() {
    local home=$tmp/run
    rm -rf "$home"
    CRITERION_HOME=$home "$1" --bench --exact "$2" --noplot \
        --warm-up-time 0.5 --measurement-time "$meas" >/dev/null 2>&1
    python3 - "$home" <<'EOF'
import glob, json, sys
files = glob.glob(sys.argv[1] + "/**/new/sample.json", recursive=True)
if len(files) != 1:
    sys.exit("no sample written")
s = json.load(open(files[0]))
print(min(t / n for t, n in zip(s["times"], s["iters"])))
EOF
}

git_desc=$(git describe --always --dirty)
printf '%-58s %8s %17s  %s\n' "block (B = working tree $git_desc, A = $short)" "B/A" "pairs min..max" ""
while read -r name b_exe; do
    a_exe=$(awk -v n="$name" '$1 == n { print $2 }' <<<"$a_bins")
    if [ -z "$a_exe" ]; then
        echo "$name: new in the working tree (no such bench at $short)"
        continue
    fi
    [ "$a_exe" != "$b_exe" ] || { echo "bench-compare: A and B are one executable ($a_exe)" >&2; exit 1; }
    comm -12 <("$a_exe" --bench --list 2>/dev/null | sed -n 's/: benchmark$//p' | sort) \
             <("$b_exe" --bench --list 2>/dev/null | sed -n 's/: benchmark$//p' | sort) \
        >"$tmp/both"
    comm -13 <("$a_exe" --bench --list 2>/dev/null | sed -n 's/: benchmark$//p' | sort) \
             <("$b_exe" --bench --list 2>/dev/null | sed -n 's/: benchmark$//p' | sort) |
        sed "s/^/$name: new in the working tree: /"
    while IFS= read -r id; do
        grep -Eq -- "$filter" <<<"$name/$id" || continue
        ratios=()
        for _ in $(seq "$rounds"); do
            ta=$(run "$a_exe" "$id")
            tb=$(run "$b_exe" "$id")
            ratios+=("$(python3 -c "print($tb / $ta)")")
        done
        python3 - "$name/$id" "${ratios[@]}" <<'EOF'
import statistics, sys
name, rs = sys.argv[1], sorted(float(r) for r in sys.argv[2:])
med = statistics.median(rs)
note = "slower" if rs[0] > 1.02 else "faster" if rs[-1] < 0.98 else ""
print(f"{name:<58} {med:8.3f} {rs[0]:8.3f}..{rs[-1]:<8.3f} {note}")
EOF
    done <"$tmp/both"
done <<<"$b_bins"
echo "(B/A of the fastest sample's time per iteration, the median of $rounds pairs; 'slower'/'faster': every pair beyond 2 %)"

#!/usr/bin/env bash
# The record with the ego's intent given (README, docs/table1.md: v6-v4-ens6-qr), from nothing.
#
# Everything the record reads is made again under ROOT (default: the current folder):
# - the standard preset, five `varied` runs and the `town` validation family, merged as
#   docs/results.md ("3000 more `varied` clips" and the sections it cites) merged them;
# - three networks on the 9981 training clips and three on the 12981;
# - their predictions with queue release on val, val_family2 and test;
# - the ensemble chosen on val pooled with val_family2, the supervised reference trained on
#   the same 12981 clips, and the test table, read once.
# The validation families' dataset grows here from the 12981-clip one, so that it links its
# features; the clips read from it are the same as the record's.
#
#     bash benchmarks/reproduce_intent_record.sh /data/raist-record
#
# Every step resumes: a finished simulation, merge, training or prediction file is kept, an
# interrupted one goes on (raist simulate and raist benchmark resume themselves); run it again
# after a stop. On 2 idle cores it should take about 4 hours (docs/benchmarks.md,
# "Reproducing the record with the intent given").
#
# The record's networks were trained before commit 0ef8b9d, which gave size-pooled batches a
# new draw every epoch (docs/results.md, first section); to train them as they were, run the
# script with the code of an earlier commit on PYTHONPATH:
#
#     git worktree add ../raist-0d5c053 0d5c053
#     PYTHONPATH=../raist-0d5c053/src bash ../raist-0d5c053/benchmarks/reproduce_intent_record.sh DIR
#
# Settings (environment): SCALE=0.005 makes every run that many times smaller, to see the
# chain through in minutes (its figures mean nothing); RAIST and PYTHON name the commands
# (default: raist and python on PATH); WORKERS the simulation processes; PARALLEL the
# trainings side by side; BENCH_FLAGS more flags of raist benchmark (with SCALE:
# "--epochs 1 --average-from none").
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=${1:-.}
RAIST=${RAIST:-raist}
PYTHON=${PYTHON:-python}
SCALE=${SCALE:-1}
WORKERS=${WORKERS:-2}
PARALLEL=${PARALLEL:-2}
BENCH_FLAGS=${BENCH_FLAGS:-}
SEEDS=3
ROW=raist-intent-lw-d0
MIX_CV3=crossing_vehicle=3,crossing_pedestrian=2,parked_vehicle=3,congestion=2,sign=1,red_light=1,go=2
MIX_CV5=crossing_vehicle=5,crossing_pedestrian=2,parked_vehicle=3,congestion=2,sign=1,red_light=1,go=2

mkdir -p "$ROOT"
cd "$ROOT"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

say() { printf '\n== %s\n' "$*"; }

# clips N: N scaled by SCALE (at least 24, so every split of a smoke run holds clips)
clips() { "$PYTHON" -c "import sys; print(max(24, round(int(sys.argv[1]) * float(sys.argv[2]))))" "$1" "$SCALE"; }

# simulate OUT SEED CLIPS FAMILY MIX: a training run of one family (no test networks)
simulate() {
    say "simulate $1"
    "$RAIST" simulate --out "$1" --clips "$(clips "$3")" --seed "$2" --family "$4" \
        --networks-per-family 16 --test-networks-per-family 0 --workers "$WORKERS" --mix "$5"
}

# merge BASE EXTRA OUT [SPLIT]: benchmarks/add_training_clips.py, once (splits.json is its last file)
merge() {
    if [[ -f "$3/splits.json" ]]; then say "merged already: $3"; return; fi
    say "merge $2 into $1 -> $3"
    "$PYTHON" "$HERE/add_training_clips.py" --base "$1" --extra "$2" --out "$3" --split "${4:-train}"
}

# train DATA OUT: the record's row, seeds 1-3, with the range and supervised rows beside it
# (the paper-faithful row is left out: docs/table1.md has it on the standard split)
train() {
    say "train $ROW on $1 -> $2"
    "$RAIST" benchmark --out "$2" --data "$1" --backbone mobilenetv2 \
        --methods range supervised-tracks-intent --ablations --no-paper-row --seeds "$SEEDS" \
        --ensembles --parallel "$PARALLEL" --add "$ROW=--ego-intent --head-listwise 1" \
        --compare "$ROW" $BENCH_FLAGS
}

# queue_release BENCH: each network's predictions with queue release, at delta 0
queue_release() {
    local seed split out
    for seed in $(seq 1 "$SEEDS"); do
        for split in val val_family2 test; do
            out="runs/qr/$1/predictions/$ROW-s$seed.$split.jsonl"
            if [[ -f "$out" ]]; then continue; fi
            say "identify $1 seed $seed on $split (queue release)"
            "$RAIST" identify --ckpt "runs/$1/$ROW-s$seed/best.pt" \
                --data data/standard-intent-valfam2 --split "$split" --delta 0 --queue-release \
                --out "$out"
        done
    done
}

# the whole chain is one function, read in full before it runs: the file may change meanwhile
main() {
    # the data: the standard preset with the route's turn, then the families added to it
    say "simulate data/standard"
    "$RAIST" simulate --preset standard --out data/standard --clips "$(clips 4800)" \
        --workers "$WORKERS"
    say "write the intent: data/standard-intent"    # it resumes, clip by clip
    "$PYTHON" "$HERE/write_ego_intent.py" --data data/standard --out data/standard-intent
    simulate data/varied 5 2500 varied "$MIX_CV3"
    simulate data/varied3 7 2500 varied "$MIX_CV5"
    simulate data/varied2 6 2500 varied "$MIX_CV3"
    simulate data/town 8 2000 town "$MIX_CV3"
    simulate data/varied5 12 3000 varied "$MIX_CV5"
    merge data/standard-intent data/varied data/standard-intent-varied
    merge data/standard-intent-varied data/varied3 data/standard-intent-varied3
    merge data/standard-intent-varied3 data/varied2 data/standard-intent-varied4      # 9981 clips

    # the networks: each dataset is merged after the one it grows has its features, so that
    # it links them and extracts only its own clips
    train data/standard-intent-varied4 runs/bench-route-varied4
    merge data/standard-intent-varied4 data/varied5 data/standard-intent-varied6      # 12981 clips
    train data/standard-intent-varied6 runs/bench-route-varied6
    # val and test as everywhere, and the town family as val_family2 (its training split,
    # the 12981 clips, is not read below)
    merge data/standard-intent-varied6 data/town data/standard-intent-valfam2 val_family2
    queue_release bench-route-varied4
    queue_release bench-route-varied6

    say "the ensemble, chosen on val pooled with val_family2"
    "$PYTHON" "$HERE/ensemble_benchmarks.py" --data data/standard-intent-valfam2 \
        --choose-on val val_family2 --member runs/qr/bench-route-varied6 "$ROW" \
        --member runs/qr/bench-route-varied4 "$ROW" --seeds "$SEEDS" --name v6-v4-ens6-qr \
        --out runs/townens

    say "the supervised reference on the same 12981 clips"
    mkdir -p runs/town runs/stack
    if [[ ! -f runs/town/sup-v6.test.at-val.jsonl ]]; then
        "$RAIST" baseline --data data/standard-intent-varied6 --method supervised-tracks \
            --ego-intent --name sup-v6@val --split test --save runs/stack/sup-v6.npz \
            --out runs/town/sup-v6.test.at-val.jsonl
    fi
    for split in val val_family2 test; do
        if [[ -f "runs/town/sup-v6-d0.$split.jsonl" ]]; then continue; fi
        "$RAIST" baseline --data data/standard-intent-valfam2 --method supervised-tracks \
            --ego-intent --name sup-v6 --split "$split" --load runs/stack/sup-v6.npz --delta 0 \
            --epsilon 0 --out "runs/town/sup-v6-d0.$split.jsonl"
    done

    say "test, read once: the record against the reference"
    "$RAIST" evaluate --data data/standard-intent-valfam2 --split test \
        --predictions runs/townens/v6-v4-ens6-qr.test.jsonl runs/townens/v6-v4-ens6-qr.test.at-val.jsonl \
        runs/town/sup-v6-d0.test.jsonl runs/town/sup-v6.test.at-val.jsonl \
        --compare v6-v4-ens6-qr sup-v6 --md runs/townens/record.test.md \
        --json runs/townens/record.test.json
}

main

#!/usr/bin/env bash
# How the shipped policy (wta_jax/data/policy/params.msgpack = checkpoints/shipped/params.msgpack) was made:
# the default GSPPO run, then imitation of exact plans in two stages, then 40 GSPPO updates with the imitation
# term (checkpoints/imitation_v3_bc02, the policy shipped before), then DAgger: three rounds of its own plans
# labelled by the best completions. Each stage is skipped where its output exists (rerun after deleting it).
# About 130 min on the 2-core CPU of this project with other jobs beside it: the exact plans of the sets about 35
# (solved once, cached beside each set as <set>.optima.npz), the cloning 40, the default run 12-20, the RL stage
# 8, DAgger 25-50. Run from the repository root: bash experiments/studies/shipped_policy.sh
set -euo pipefail
PY=${PY:-.venv/bin/python}
WTA=${WTA:-.venv/bin/wta}
S=experiments/results/sets
mkdir -p "$S"

# 1. The default run: GSPPO on 1,000 s1 scenarios of the bundled map, 4.3 M env steps (~18 min).
[ -f checkpoints/default/params.msgpack ] || "$WTA" train --family s1 --out checkpoints/default

# 2. The training sets (Helsinki: the bundled map; Aachen: tests/data/maps/aachen_melaten).
#    Made in experiments/results/sets (experiments.common.make_set: train_<family>_<count>_<seed>.npz, aachen_...).
"$PY" - <<'EOF'
from experiments.common import make_set
for fam, count, seed, where in [("s1", 1000, 0, None), ("s2", 1000, 0, None), ("s3", 1000, 0, None),
                                ("s1", 3000, 1, None), ("s2", 3000, 1, None), ("s3", 3000, 1, None),
                                ("s1", 2000, 2, "tests/data/maps/aachen_melaten")]:
    make_set(fam, count, seed, map_path=where, prefix="aachen" if where else "train")
EOF

# 3. Cloning the exact plans: 1,200 steps on s1 (Helsinki and Aachen), s2, s3, then 4,000 more with 3,000 more
#    s2 plans (cosine learning rate); the step with the best validation gap is exported.
[ -f checkpoints/imitation_more/params.msgpack ] || "$PY" -m experiments imitation --steps 1200 --eval-every 200 \
    --out checkpoints/imitation_more --name imitation_more \
    --sets s1=$S/train_s1_3000_1.npz s1=$S/aachen_s1_2000_2.npz s3=$S/train_s3_3000_1.npz
[ -f checkpoints/imitation_v3/params.msgpack ] || "$PY" -m experiments imitation \
    --init checkpoints/imitation_more/params.msgpack --steps 4000 --eval-every 500 --lr 3e-4 --lr-end 3e-5 \
    --out checkpoints/imitation_v3 --name imitation_v3 \
    --sets s1=$S/train_s1_3000_1.npz s1=$S/aachen_s1_2000_2.npz s2=$S/train_s2_3000_1.npz s3=$S/train_s3_3000_1.npz

# 4. RL with the imitation term on the three 1,000-scenario sets (padded to 10 units, 6 targets, 30 paths).
[ -f checkpoints/imitation_v3_bc02/params.msgpack ] || "$WTA" train --algo gsppo \
    --set $S/train_s1_1000_0.npz $S/train_s2_1000_0.npz $S/train_s3_1000_0.npz \
    --init checkpoints/imitation_v3/params.msgpack --updates 40 --lr-start 1e-4 --lr-end 3e-5 \
    --ent-start 0.001 --ent-end 0 --imitation-coef 0.2 --out checkpoints/imitation_v3_bc02

# 5. DAgger (Ross et al. 2011) from it: 3 rounds of 200 cloning steps on the exact plans of s1-s3 and the labelled
#    own plans of s1 and s3 (each state labelled by the first decision of the best completion of the plan so
#    far); the step with the best validation gap is exported (step 150, in round 1).
[ -f checkpoints/shipped/params.msgpack ] || "$PY" -m experiments imitation \
    --init checkpoints/imitation_v3_bc02/params.msgpack --families s1 s2 s3 --dagger-families s1 s3 \
    --dagger-rounds 3 --steps 200 --eval-every 50 --lr 3e-4 --lr-end 3e-5 --out checkpoints/shipped --name dagger

echo "made checkpoints/shipped/params.msgpack; to ship it: copy it to wta_jax/data/policy/params.msgpack (a test"
echo "keeps the two equal)"

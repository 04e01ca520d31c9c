#!/bin/bash
cd /work/main && . scripts/env.sh
NAME=$1; DOM=$2; NODE=$3; shift 3
OUT=/tmp/attack3/out/$NAME; rm -rf $OUT; mkdir -p $OUT
( cd /tmp/attack3 && timeout 120 rrr3 paper triangle-constant-pid_afc --mode realtime --duration 4 --domain $DOM --jobs 1 --out $OUT > $OUT/runner.log 2>&1; echo $? > $OUT/rc ) &
RP=$!
ROS_DOMAIN_ID=$DOM ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST timeout 30 python /tmp/attack3/param_atk.py $NODE "$@" --delay 0.5 2> $OUT/atk.log
wait $RP; echo "== $NAME rc=$(cat $OUT/rc) $(grep set: $OUT/atk.log | cut -c1-200)"; grep -E "^\[1/1\]" $OUT/runner.log
python -c "import json,glob; s=json.load(open(glob.glob('$OUT/runs/*/summary.json')[0])); print(s['status'], s['reasons'], s['nodes']['controller_node'].get('mode'))"

#!/usr/bin/env bash
# branch_watch.sh NAME STEP...: each time run NAME's newest checkpoint is one of STEPs, pause
# the run (SIGSTOP), copy its folder to NAME-cSTEP (a branch point for resumed variants), and
# let it go on (SIGCONT).
: "${EXP:?set EXP to the scratch folder}"
name=$1; shift
cd $EXP
for s in "$@"; do
  step=$(printf 'step-%08d' $s)
  while [ "$(cat $name/checkpoints/latest 2>/dev/null)" != "$step" ]; do sleep 3; done
  pid=$(pgrep -f "demo --out $EXP/$name ")
  [ -n "$pid" ] && kill -STOP $pid
  sleep 2
  cp -a $name $name-c$s
  [ -n "$pid" ] && kill -CONT $pid
  echo "$(date -u +%FT%TZ) branched $name at $step (pid $pid paused for the copy)" >> worker.log
done

#!/usr/bin/env bash
# Pops one line at a time from queue.txt (under flock) and runs it; stops when the queue is empty.
: "${EXP:?set EXP to the scratch folder}"
cd $EXP
while true; do
  cmd=$(flock queue.lock bash -c 'l=$(head -n1 queue.txt); [ -n "$l" ] && sed -i 1d queue.txt; echo "$l"')
  [ -z "$cmd" ] && break
  echo "$(date -u +%FT%TZ) START $cmd" >> worker.log
  bash -c "$cmd"
  echo "$(date -u +%FT%TZ) END rc=$? $cmd" >> worker.log
done

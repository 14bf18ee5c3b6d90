#!/usr/bin/env bash
# worker.sh: (any issue's experiments) pops one line at a time from $EXP/queue.txt (under flock) and runs it; stops when
# the queue is empty. Start two for two single-threaded runs at once.
: "${EXP:?set EXP to the scratch folder}"
cd "$EXP" || exit 1
touch queue.lock queue.txt
while true; do
  cmd=$(flock queue.lock bash -c 'l=$(head -n1 queue.txt); [ -n "$l" ] && sed -i 1d queue.txt; echo "$l"')
  [ -z "$cmd" ] && break
  echo "$(date -u +%FT%TZ) START $cmd" >> worker.log
  bash -c "$cmd"
  echo "$(date -u +%FT%TZ) END rc=$? $cmd" >> worker.log
done

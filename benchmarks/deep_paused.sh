#!/usr/bin/env bash
# Run a command with this project's own background training runs stopped (SIGSTOP) and
# continue them afterwards (SIGCONT), so that a throughput benchmark does not compete with
# them for the CPU. Only pids listed in runs/*/*.pid whose command line is a
# `kspin.deep.train` process are touched. Usage: benchmarks/deep_paused.sh CMD ARGS...
set -u
pids=""
for f in runs/*/*.pid; do
  [ -f "$f" ] || continue
  p=$(cat "$f")
  [ -r "/proc/$p/cmdline" ] || continue  # stale pid file: that run has ended
  if tr '\0' ' ' < "/proc/$p/cmdline" 2>/dev/null | grep -q "kspin.deep.train"; then
    pids="$pids $p"
  fi
done
for p in $pids; do kill -STOP "$p"; done
"$@"; rc=$?
for p in $pids; do kill -CONT "$p"; done
exit $rc

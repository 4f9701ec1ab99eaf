#!/usr/bin/env bash
# Run a command with this project's own background training runs stopped (SIGSTOP) and
# continue them afterwards (SIGCONT), so that a throughput benchmark does not compete with
# them for the CPU. Touches the pids listed in runs/*/*.pid whose command line is a
# `kspin.deep.train` or `kspin.deep.sweep` process or a launcher of them
# (benchmarks/bench_*_quality.py chains, a shell script), and every descendant of those. Usage: benchmarks/deep_paused.sh CMD ARGS...
set -u
descendants() {
  local c
  for c in $(pgrep -P "$1" 2>/dev/null); do echo "$c"; descendants "$c"; done
}
pids=""
for f in runs/*/*.pid; do
  [ -f "$f" ] || continue
  p=$(cat "$f")
  [ -r "/proc/$p/cmdline" ] || continue  # stale pid file: that run has ended
  if tr '\0' ' ' < "/proc/$p/cmdline" 2>/dev/null | grep -qE "kspin\.deep\.(train|sweep)|_quality\.py|\.sh( |$)"; then
    pids="$pids $p $(descendants "$p" | tr '\n' ' ')"
  fi
done
# never stop this script or a process it runs under (a launcher that calls it)
ancestors=" $$ "
a=$$
while [ "$a" -gt 1 ] 2>/dev/null; do
  a=$(ps -o ppid= -p "$a" 2>/dev/null | tr -d ' ')
  [ -n "$a" ] || break
  ancestors="$ancestors$a "
done
stopped=""
for p in $pids; do
  case "$ancestors" in *" $p "*) continue ;; esac
  kill -STOP "$p" 2>/dev/null && stopped="$stopped $p"
done
resume() { for p in $stopped; do kill -CONT "$p" 2>/dev/null; done; }
trap resume EXIT
# the command runs as a child we wait for, so that INT / TERM reach the traps at once
# (and the runs continue) instead of after the command ends
trap 'kill -TERM "$child" 2>/dev/null; exit 130' INT TERM
"$@" &
child=$!
wait "$child"; rc=$?
exit $rc

#!/usr/bin/env bash
# Start (or resume) the Table 2 campaign in the background, from a frozen copy of the code.
#
#   benchmarks/campaign/start.sh [SPEC.toml ...]      # default: the stages still to run
#
# - First it restores the unfinished points of these specs that an earlier session saved into
#   the repository (benchmarks/campaign/inflight.py save, committed at that session's end)
#   where runs/ has no progress of its own, so that the sweep resumes them instead of starting them again.
# - The code comes from a detached git work tree at this checkout's HEAD (../campaign by
#   default, CAMPAIGN_TREE to change it), created or moved to HEAD here, so that editing
#   this checkout while the campaign runs cannot change a point halfway; its runs/ is a
#   link to this checkout's runs/, where the points live.
# - Two phases, one after the other. First FIRST_POINTS (default 1) points of the specs in
#   FIRST (default: none): for DDPG points, whose replay buffers are too large to be saved
#   into the repository, so that one runs at a session's start, while the session has the
#   ~2.5 h it needs. Then the queue of the specs given (default: stage 3's Ant PPO+H and the
#   K ablation, whose unfinished point inflight.py carries to the next session; then stage
#   5a; then Humanoid, which the campaign makes optional), as one queue of points (python -m
#   kspin.deep.sweep A.toml B.toml ..., docs/sweeps.md), one at a time (JOBS to change it:
#   the later stages train each point's seeds in two groups of processes, so one point keeps
#   both cores busy; README). The log is appended to runs/table2/campaign.log.
# - BACKFILL=1 runs the two phases at the same time instead, the second at the lowest CPU
#   priority (nice 19, in the same session and so the same scheduler autogroup as the
#   first, without which nice does nothing against it): it takes only what the first leaves
#   idle, such as the core a DDPG point's smaller seed group frees for its last ~half hour,
#   and both cores once the first phase ends. Its queue must then hold PPO points only (the
#   points inflight.py can carry): a DDPG point started at low priority would not finish in
#   the session, and could not be carried to the next (finished points do not count). A
#   point left to run in both FIRST and the queue is refused too: it would run at nice 19,
#   the queue's sweep taking its lock first. (Nice works this way where the kernel groups
#   by session, sched_autogroup_enabled = 1, and the processes share one CPU cgroup, as
#   here.)
# - The pid written to runs/table2/sweep.pid is the background shell that runs the phases,
#   so that benchmarks/deep_paused.sh pauses it, its sweep and their workers while something
#   is timed; stop the campaign with kill -- -PID (its process group).
# - It refuses to start while a sweep of this campaign is still running, and where the
#   installed torch, numpy, Gymnasium or MuJoCo is not the version every point ran under
#   (constraints.txt, checked by stack.py; STACK_CHECK=0 skips the check).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
tree=${CAMPAIGN_TREE:-$root/../campaign}
jobs=${JOBS:-1}
read -r -a first <<< "${FIRST-}"
first_points=${FIRST_POINTS:-1}
backfill=${BACKFILL:-0}
specs=("$@")
if [ ${#specs[@]} -eq 0 ]; then
  specs=(benchmarks/campaign/stage3_ant_pph.toml benchmarks/campaign/stage4_k_ablation.toml
         benchmarks/campaign/stage5a_ddpg.toml benchmarks/campaign/stage3_humanoid.toml)
fi
mkdir -p runs/table2
pidfile=runs/table2/sweep.pid
if [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null \
   && tr '\0' ' ' < "/proc/$(cat "$pidfile")/cmdline" | grep -qE "kspin.deep.sweep|start.sh"; then
  echo "error: a campaign sweep is running (pid $(cat "$pidfile")); stop it first" >&2
  exit 2
fi
python=${PYTHON:-$root/.venv/bin/python}
# every point runs under the pinned stack (constraints.txt; STACK_CHECK=0 to skip)
case "${STACK_CHECK:-1}" in
  1) "$python" benchmarks/campaign/stack.py || exit 2 ;;
  0) ;;
  *) echo "error: STACK_CHECK: got '${STACK_CHECK}', accepted: 0 or 1" >&2; exit 2 ;;
esac
# BACKFILL's settings checked before anything is restored or moved
case "$backfill" in
  0) ;;
  1) [ ${#first[@]} -gt 0 ] || { echo "error: BACKFILL=1 needs FIRST (the phase it backfills)" >&2; exit 2; }
     PYTHONPATH="$root" "$python" - "${first[@]}" -- "${specs[@]}" <<'PY' || exit 2
import sys
from kspin.deep.sweep import parse_spec, spec_point_status
cut = sys.argv.index("--")
first = {p.dir.resolve() for s in sys.argv[1:cut] for p in parse_spec(s).points}
queue = [(s, sp, p) for s in sys.argv[cut + 1:] for sp in [parse_spec(s)] for p in sp.points
         if spec_point_status(sp, p)[0] not in ("done", "archived")]  # what is left to run
bad = [f"{p.name} ({p.config.algo}) in {s}" for s, _, p in queue if p.config.algo != "ppo"]
if bad:
    sys.exit("error: BACKFILL=1 runs the queue at low priority beside FIRST: it must hold "
             "PPO points only (inflight.py carries them), got " + "; ".join(bad))
both = [f"{p.name} in {s}" for s, _, p in queue if p.dir.resolve() in first]
if both:
    sys.exit("error: BACKFILL=1: a point in both FIRST and the queue would run at the "
             "queue's low priority; keep them apart, got " + "; ".join(both))
PY
     ;;
  *) echo "error: BACKFILL: got '$backfill', accepted: 0 or 1" >&2; exit 2 ;;
esac
# (a snapshot saved by other kspin/ code stops here, naming the files: check them, then run
# inflight.py restore --accept-code-change and start again)
PYTHONPATH="$root" "$python" benchmarks/campaign/inflight.py restore "${first[@]}" "${specs[@]}"
if git -C "$tree" rev-parse --git-dir > /dev/null 2>&1; then
  git -C "$tree" checkout -q --detach "$(git rev-parse HEAD)"
else
  git worktree add -q --detach "$tree" HEAD
fi
[ -e "$tree/runs" ] || ln -s "$root/runs" "$tree/runs"
cd "$tree"
for s in "${first[@]}" "${specs[@]}"; do  # every spec valid before anything starts
  PYTHONPATH="$tree" "$python" -m kspin.deep.sweep "$s" --status > /dev/null
done
echo "$(date -u +%FT%TZ) start $(git rev-parse --short HEAD): first ${first_points} of" \
     "[${first[*]}], then ${specs[*]}$([ "$backfill" = 1 ] && echo ' (backfill: at once, nice 19)')" \
     >> runs/table2/campaign.log
phases() {
  trap '' HUP
  if [ "$backfill" = 1 ]; then
    nice -n 19 "$python" -m kspin.deep.sweep "${specs[@]}" --jobs "$jobs" &
    queue=$!
  fi
  if [ ${#first[@]} -gt 0 ]; then
    "$python" -m kspin.deep.sweep "${first[@]}" --jobs "$jobs" --max-points "$first_points" \
      || true  # 1 while points remain: the second phase runs them or the others
  fi
  if [ "$backfill" = 1 ]; then
    wait "$queue"  # the queue's exit status is the campaign's
  else
    "$python" -m kspin.deep.sweep "${specs[@]}" --jobs "$jobs"
  fi
}
export PYTHONPATH="$tree" MUJOCO_GL=egl
setsid bash -c "$(declare -p first specs jobs first_points backfill python; declare -f phases); phases" \
  >> runs/table2/campaign.log 2>&1 < /dev/null &
echo $! > "$root/$pidfile"
echo "campaign started: pid $(cat "$root/$pidfile"), code $(git rev-parse --short HEAD) in $tree," \
     "log $root/runs/table2/campaign.log"

#!/usr/bin/env bash
# Start (or resume) the Table 2 campaign in the background, from a frozen copy of the code.
#
#   benchmarks/campaign/start.sh [SPEC.toml ...]      # default: the stages still to run
#
# - The code comes from a detached git work tree at this checkout's HEAD (../campaign by
#   default, CAMPAIGN_TREE to change it), created or moved to HEAD here, so that editing
#   this checkout while the campaign runs cannot change a point halfway; its runs/ is a
#   link to this checkout's runs/, where the points live.
# - The specs run as one queue of points (python -m kspin.deep.sweep A.toml B.toml ...,
#   docs/sweeps.md), one at a time (JOBS to change it: the later stages train each point's seeds
#   in two groups of processes, so one point keeps both cores busy; README), the log appended to
#   runs/table2/campaign.log.
# - The pid written to runs/table2/sweep.pid is the sweep process itself, so that
#   benchmarks/deep_paused.sh pauses it and its workers while something is timed.
# - It refuses to start while a sweep of this campaign is still running.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
tree=${CAMPAIGN_TREE:-$root/../campaign}
jobs=${JOBS:-1}
specs=("$@")
if [ ${#specs[@]} -eq 0 ]; then
  specs=(benchmarks/campaign/stage3_ant_pph.toml benchmarks/campaign/stage5a_ddpg.toml
         benchmarks/campaign/stage4_k_ablation.toml benchmarks/campaign/stage3_humanoid.toml)
fi
mkdir -p runs/table2
pidfile=runs/table2/sweep.pid
if [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null \
   && tr '\0' ' ' < "/proc/$(cat "$pidfile")/cmdline" | grep -q "kspin.deep.sweep"; then
  echo "error: a campaign sweep is running (pid $(cat "$pidfile")); stop it first" >&2
  exit 2
fi
if git -C "$tree" rev-parse --git-dir > /dev/null 2>&1; then
  git -C "$tree" checkout -q --detach "$(git rev-parse HEAD)"
else
  git worktree add -q --detach "$tree" HEAD
fi
[ -e "$tree/runs" ] || ln -s "$root/runs" "$tree/runs"
python=${PYTHON:-$root/.venv/bin/python}
cd "$tree"
for s in "${specs[@]}"; do  # every spec valid before anything starts
  PYTHONPATH="$tree" "$python" -m kspin.deep.sweep "$s" --status > /dev/null
done
echo "$(date -u +%FT%TZ) start $(git rev-parse --short HEAD): ${specs[*]}" >> runs/table2/campaign.log
PYTHONPATH="$tree" MUJOCO_GL=egl nohup "$python" -m kspin.deep.sweep "${specs[@]}" \
  --jobs "$jobs" >> runs/table2/campaign.log 2>&1 &
echo $! > "$root/$pidfile"
echo "campaign started: pid $(cat "$root/$pidfile"), code $(git rev-parse --short HEAD) in $tree," \
     "log $root/runs/table2/campaign.log"

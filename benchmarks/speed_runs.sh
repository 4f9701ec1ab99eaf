# The speed measurements of docs/benchmarks.md ("Seed groups, bfloat16, and where one
# iteration's time goes"), in the order they ran. Run it paused:
#   bash benchmarks/speed_runs.sh
set -ex
cd "$(dirname "$0")/.."
P=.venv/bin/python
$P benchmarks/bench_ppo_throughput.py --seed-counts 8 20 --steps 4096 --repeats 2 --kspin-groups 2 --out docs/results/throughput_groups.json
$P benchmarks/bench_offpolicy_throughput.py --seed-counts 8 20 --steps 1000 --repeats 2 --kspin-groups 2 --out docs/results/throughput_ddpg_groups.json
R=docs/results/profile
$P benchmarks/profile_iteration.py --algo ppo --seeds 20 --threads 2 --out $R/ppo_20seeds_one_process.json > $R/ppo_20seeds_one_process.txt 2>&1
taskset -c 0 $P benchmarks/profile_iteration.py --algo ppo --seeds 10 --threads 1 --out $R/ppo_20seeds_group0.json > $R/ppo_20seeds_group0.txt 2>&1 &
taskset -c 1 $P benchmarks/profile_iteration.py --algo ppo --seeds 10 --threads 1 --out $R/ppo_20seeds_group1.json > $R/ppo_20seeds_group1.txt 2>&1
wait
taskset -c 0 $P benchmarks/profile_iteration.py --algo ppo --seeds 10 --threads 1 --set 'precision="bf16"' --out $R/ppo_20seeds_group0_bf16.json > $R/ppo_20seeds_group0_bf16.txt 2>&1 &
taskset -c 1 $P benchmarks/profile_iteration.py --algo ppo --seeds 10 --threads 1 --set 'precision="bf16"' --out $R/ppo_20seeds_group1_bf16.json > $R/ppo_20seeds_group1_bf16.txt 2>&1
wait
$P benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 --seeds 8 --threads 2 --iteration-steps 200 --out $R/ddpg_8seeds_one_process.json > $R/ddpg_8seeds_one_process.txt 2>&1
taskset -c 0 $P benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 --seeds 4 --threads 1 --iteration-steps 200 --out $R/ddpg_8seeds_group0.json > $R/ddpg_8seeds_group0.txt 2>&1 &
taskset -c 1 $P benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 --seeds 4 --threads 1 --iteration-steps 200 --out $R/ddpg_8seeds_group1.json > $R/ddpg_8seeds_group1.txt 2>&1
wait
taskset -c 0 $P benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 --seeds 4 --threads 1 --iteration-steps 200 --set 'precision="bf16"' --out $R/ddpg_8seeds_group0_bf16.json > $R/ddpg_8seeds_group0_bf16.txt 2>&1 &
taskset -c 1 $P benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 --seeds 4 --threads 1 --iteration-steps 200 --set 'precision="bf16"' --out $R/ddpg_8seeds_group1_bf16.json > $R/ddpg_8seeds_group1_bf16.txt 2>&1
wait
# the H-term's cost: PPO against PPO+H, 8 seeds, one thread
$P benchmarks/profile_iteration.py --algo ppo --seeds 8 --threads 1 --set lam=0.0 --out $R/ppo_8seeds_lam0.json > $R/ppo_8seeds_lam0.txt 2>&1
$P benchmarks/profile_iteration.py --algo ppo --seeds 8 --threads 1 --out $R/pph_8seeds.json > $R/pph_8seeds.txt 2>&1
# torch.compile, and the update loop (seeds per process; against the loop before its restructuring)
$P benchmarks/bench_compile.py --seeds 20 8 --out docs/results/compile.json
$P benchmarks/bench_update_loop.py --seeds 1 2 5 10 20 --repeats 2 --out docs/results/update_loop_seeds.json
$P benchmarks/bench_update_loop.py --seeds 10 20 --lam 0 0.125 --against 2f5d6c4 --repeats 2 --out docs/results/update_loop.json
$P benchmarks/bench_mlp_backward.py --repeats 4 > docs/results/mlp_backward.txt
# glibc's allocator thresholds raised: the MLP step alone, and the update
T=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824
GLIBC_TUNABLES=$T $P benchmarks/bench_mlp_backward.py --repeats 3 > docs/results/mlp_backward_tunables.txt
$P benchmarks/bench_update_loop.py --seeds 10 20 --repeats 2 --out docs/results/update_loop_malloc_default.json
GLIBC_TUNABLES=$T $P benchmarks/bench_update_loop.py --seeds 10 20 --repeats 2 --out docs/results/update_loop_malloc_tunables.json
echo CHAIN DONE

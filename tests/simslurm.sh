#!/usr/bin/env bash
# simslurm.sh COMMAND... - a Slurm cluster on simulated nodes, for trying
# brickvol as users launch it: run inside tests/simnodes.sh, it starts munged
# and slurmctld (on the bridge, as host "bvctl") and a slurmd in each node's
# namespace, under a configuration of its own in a temporary folder, runs
# COMMAND with SLURM_CONF pointing there (srun, sbatch and squeue then talk
# to this cluster), and stops every daemon it started when COMMAND ends.
#
#   tests/simnodes.sh run -n 2 -- tests/simslurm.sh srun -N 2 -n 2 hostname
#
# Needs Debian's slurm-wlm and munge (not installed by scripts/deps.sh: the
# test suite does not use Slurm). Exit status: COMMAND's, 2 when a daemon
# does not start.
set -u
[ -n "${SIMNODES_NS:-}" ] || { echo "simslurm: run inside tests/simnodes.sh" >&2; exit 2; }
for c in munged slurmctld slurmd srun; do
  command -v $c > /dev/null || { echo "simslurm: no $c (apt-get install slurm-wlm munge)" >&2; exit 2; }
done
SD=$(mktemp -d "${TMPDIR:-/tmp}/bvslurm.XXXXXX")
chmod 755 "$SD"
pids=()
stop() {
  for p in "${pids[@]}"; do kill "$p" 2> /dev/null; done
  sleep 0.5
  for p in "${pids[@]}"; do kill -9 "$p" 2> /dev/null; done
  rm -rf "$SD"
}
trap stop EXIT
NET=${SIMNODES_SUBNET%.0/24}
IFS=, read -r -a HOSTS <<< "$SIMNODES_HOSTS"
CPUS=$(nproc)

[ -f /etc/munge/munge.key ] || { echo "simslurm: no /etc/munge/munge.key" >&2; exit 2; }
mkdir -p "$SD/munge" "$SD/state"
munged --force --socket="$SD/munge/munge.sock" --key-file=/etc/munge/munge.key \
  --pid-file="$SD/munge/munged.pid" --log-file="$SD/munge/munged.log" --seed-file="$SD/munge/seed" ||
  { echo "simslurm: munged did not start" >&2; exit 2; }
pids+=("$(cat "$SD/munge/munged.pid")")

{
  echo "ClusterName=bvsim"
  echo "SlurmctldHost=bvctl($NET.254)"
  echo "AuthType=auth/munge"
  echo "AuthInfo=socket=$SD/munge/munge.sock"
  echo "CredType=cred/munge"
  echo "SlurmUser=root"
  echo "SlurmdUser=root"
  echo "StateSaveLocation=$SD/state"
  echo "SlurmdSpoolDir=$SD/spool-%n"
  echo "SlurmctldPidFile=$SD/slurmctld.pid"
  echo "SlurmdPidFile=$SD/slurmd-%n.pid"
  echo "SlurmctldLogFile=$SD/slurmctld.log"
  echo "SlurmdLogFile=$SD/slurmd-%n.log"
  echo "SlurmctldPort=6817"
  echo "SlurmdPort=6818"
  echo "ProctrackType=proctrack/linuxproc"
  echo "TaskPlugin=task/none"
  echo "SelectType=select/linear"
  echo "MpiDefault=none"
  echo "ReturnToService=2"
  echo "JobCompType=jobcomp/none"
  echo "AccountingStorageType=accounting_storage/none"
  echo "SlurmctldTimeout=30"
  echo "SlurmdTimeout=30"
  for i in "${!HOSTS[@]}"; do
    echo "NodeName=${HOSTS[$i]} NodeAddr=$NET.$((i + 1)) NodeHostname=${HOSTS[$i]} CPUs=$CPUS State=UNKNOWN"
  done
  echo "PartitionName=sim Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES"
} > "$SD/slurm.conf"
mkdir -p "$SD/pmix"
echo "PMIxCliTmpDirBase=$SD/pmix" > "$SD/mpi.conf"
export SLURM_CONF="$SD/slurm.conf"

unshare --uts sh -c 'hostname bvctl; exec slurmctld -D -f "$0"' "$SLURM_CONF" > "$SD/slurmctld.out" 2>&1 &
pids+=($!)
disown
for h in "${HOSTS[@]}"; do
  mkdir -p "$SD/spool-$h"
  # nsenter, not ip netns exec: slurmd keeps the machine's /sys (its cgroup
  # mounts), which ip netns exec remounts away.
  # A mount namespace too, with a /tmp-like folder of the node's own for
  # Slurm's PMIx plugin (mpi.conf): the nodes share one /tmp, where each
  # step's PMIx folder would otherwise collide.
  nsenter --net="/run/netns/$SIMNODES_NS-$h" unshare --uts --mount --propagation private sh -c \
    'hostname "$1"; mount -t tmpfs tmpfs "$2" && exec slurmd -D -N "$1" -f "$0"' \
    "$SLURM_CONF" "$h" "$SD/pmix" > "$SD/slurmd-$h.out" 2>&1 &
  pids+=($!)
  disown
done
# Every node idle, or say what the daemons said.
for _ in $(seq 60); do
  up=$(sinfo -h -o '%T %D' 2> /dev/null | awk '$1 == "idle" {n += $2} END {print n + 0}')
  [ "$up" -eq ${#HOSTS[@]} ] && break
  sleep 0.5
done
if [ "$up" -ne ${#HOSTS[@]} ]; then
  echo "simslurm: $up of ${#HOSTS[@]} nodes came up" >&2
  sinfo >&2
  tail -n 5 "$SD"/*.out "$SD"/*.log >&2
  exit 2
fi
"$@"

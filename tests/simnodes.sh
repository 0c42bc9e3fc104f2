#!/usr/bin/env bash
# simnodes.sh - simulated nodes on one machine, for tests and benchmarks that
# must cross a network: each node is a network namespace with a UTS
# namespace and hostname of its own (node1 .. nodeN), joined to the others by
# a bridge this script creates, with addresses from a private /24 that exist
# only on that bridge. Open MPI starts ranks inside them through an rsh agent
# (this script again), and between nodes it can only use TCP.
#
#   tests/simnodes.sh run [-n NODES] [--rate RATE] -- COMMAND [ARGS...]
#
# runs COMMAND (on the machine, outside the nodes) with, in its environment:
#   SIMNODES_MPIRUN  mpirun and the flags that launch on the nodes: append
#                    --host node1:K,node2:K,... -np N PROGRAM ... (TCP keepalive
#                    on Open MPI's daemon connections, as on a cluster, so that
#                    mpirun notices a lost node within seconds, not minutes)
#   SIMNODES_HOSTS   node1,node2,...   SIMNODES_SUBNET  the bridge's /24
#   SIMNODES_NS      the namespaces' prefix: "$SIMNODES_NS-node2" is node2's
#                    (ip -n "$SIMNODES_NS-node2" link set eth0 down cuts it off)
# and tears everything it made down when COMMAND ends, and on SIGINT, SIGTERM
# and SIGHUP. RATE (tc's units: 10gbit, 1gbit, 500mbit) limits each node's link
# in both directions with a token bucket (tbf; this kernel has no netem).
# Names are unique per run (a random id), so two runs never collide.
#
#   tests/simnodes.sh check      exit 0 when simulated nodes can be made here,
#                                else say why and exit 77 (ctest: skipped)
#   tests/simnodes.sh [agent] HOST COMMAND...   the rsh agent mpirun calls
#                                (inside a run, where SIMNODES_NS is set)
#
# Exit status: COMMAND's; 77 when nodes cannot be made (not root, no
# namespaces, no bridge); 2 on bad usage.
set -u
SELF=$(readlink -f "$0")

die() { echo "simnodes: $*" >&2; exit 2; }

# Why simulated nodes cannot be made here (empty: they can).
why_not() {
  [ "$(id -u)" -eq 0 ] || { echo "not root (network namespaces and bridges need root)"; return; }
  command -v ip > /dev/null || { echo "no 'ip' command (Debian's iproute2)"; return; }
  command -v unshare > /dev/null || { echo "no 'unshare' command (util-linux)"; return; }
  local t="bvchk$$"
  ip netns add "$t" 2> /dev/null || { echo "cannot make a network namespace (ip netns add failed)"; return; }
  ip netns del "$t"
  ip link add "$t" type bridge 2> /dev/null || { echo "cannot make a bridge (ip link add type bridge failed)"; return; }
  ip link del "$t"
  unshare --uts true 2> /dev/null || { echo "cannot make a UTS namespace (unshare --uts failed)"; return; }
}

if [ "${1:-}" = agent ] || { [ -n "${SIMNODES_NS:-}" ] && [ "${1:-}" != run ] && [ "${1:-}" != check ]; }; then
  # Called by mpirun as AGENT [OPTIONS] HOST COMMAND...: the command is meant
  # for a remote shell (as ssh passes it), so it is joined and re-parsed.
  [ "$1" = agent ] && shift
  while [ $# -gt 0 ] && [ "${1#-}" != "$1" ]; do shift; done
  host=${1:?simnodes agent: no host}
  shift
  [ -n "${SIMNODES_NS:-}" ] || die "agent: SIMNODES_NS is not set"
  ns="$SIMNODES_NS-$host"
  ip netns list | grep -q "^$ns\b" || die "agent: no simulated node '$host'"
  exec ip netns exec "$ns" unshare --uts sh -c 'hostname "$1"; shift; eval "$*"' sh "$host" "$*"
fi

if [ "${1:-}" = check ]; then
  w=$(why_not)
  [ -z "$w" ] && exit 0
  echo "simnodes: cannot simulate nodes here: $w" >&2
  exit 77
fi

[ "${1:-}" = run ] || die "usage: simnodes.sh run [-n NODES] [--rate RATE] -- COMMAND... | check | agent HOST COMMAND..."
shift
SN_N=2 SN_RATE=""
while [ $# -gt 0 ]; do
  case $1 in
    -n) SN_N=${2:?}; shift 2 ;;
    --rate) SN_RATE=${2:?}; shift 2 ;;
    --) shift; break ;;
    *) die "unknown option '$1'" ;;
  esac
done
[ $# -gt 0 ] || die "no command to run"
[[ "$SN_N" =~ ^[1-9][0-9]?$ ]] && [ "$SN_N" -le 16 ] || die "-n $SN_N: expected 1 to 16 nodes"
w=$(why_not)
if [ -n "$w" ]; then
  echo "simnodes: cannot simulate nodes here: $w" >&2
  exit 77
fi

SN_ID=$(od -An -N3 -tx1 /dev/urandom | tr -d ' \n')
SN_PREFIX="bv$SN_ID"
SN_BR="bvb$SN_ID"
# A private /24 no route here uses yet.
for _ in $(seq 20); do
  SN_A=$(( $(od -An -N1 -tu1 /dev/urandom) )) SN_B=$(( $(od -An -N1 -tu1 /dev/urandom) ))
  SN_SUBNET="10.$SN_A.$SN_B"
  ip route | grep -q "^10\.$SN_A\.$SN_B\." || break
done

made_ns=() made_br=0
teardown() {
  trap '' INT TERM HUP
  for ns in "${made_ns[@]}"; do
    pids=$(ip netns pids "$ns" 2> /dev/null)
    [ -n "$pids" ] && kill -9 $pids 2> /dev/null
  done
  sleep 0.2
  for ns in "${made_ns[@]}"; do ip netns del "$ns" 2> /dev/null; done
  [ $made_br -eq 1 ] && ip link del "$SN_BR" 2> /dev/null
}
trap teardown EXIT
# A signal ends the command at once (it runs in the background, waited for:
# a foreground one would defer the trap until it ended), then the teardown.
child=""
forward() {
  [ -n "$child" ] && kill -"$1" "$child" 2> /dev/null
  exit "$2"
}
trap 'forward INT 130' INT
trap 'forward TERM 143' TERM
trap 'forward HUP 129' HUP

ip link add "$SN_BR" type bridge || die "cannot make bridge $SN_BR"
made_br=1
ip addr add "$SN_SUBNET.254/24" dev "$SN_BR"
ip link set "$SN_BR" up
SN_HOSTS=""
for i in $(seq "$SN_N"); do
  ns="$SN_PREFIX-node$i"
  ip netns add "$ns" || die "cannot make namespace $ns"
  made_ns+=("$ns")
  ip link add "bv${SN_ID}h$i" type veth peer name eth0 netns "$ns" || die "cannot make the link of node$i"
  ip link set "bv${SN_ID}h$i" master "$SN_BR" up
  ip -n "$ns" link set lo up
  # A node's kernel gives up on unacknowledged data after ~13 s, not Linux's
  # default ~15 min (tcp_retries2 15): Open MPI's daemon on a node cut off
  # otherwise waits that long for output it forwards to mpirun.
  ip netns exec "$ns" sysctl -qw net.ipv4.tcp_retries2=5 || die "cannot set tcp_retries2 on node$i"
  ip -n "$ns" addr add "$SN_SUBNET.$i/24" dev eth0
  ip -n "$ns" link set eth0 up
  if [ -n "$SN_RATE" ]; then
    tc -n "$ns" qdisc add dev eth0 root tbf rate "$SN_RATE" burst 256kb latency 50ms || die "tc: cannot limit node$i to $SN_RATE"
    tc qdisc add dev "bv${SN_ID}h$i" root tbf rate "$SN_RATE" burst 256kb latency 50ms || die "tc: cannot limit node$i to $SN_RATE"
  fi
  SN_HOSTS="${SN_HOSTS:+$SN_HOSTS,}node$i"
done

MPIEXEC=${MPIEXEC:-mpirun}
export SIMNODES_NS="$SN_PREFIX" SIMNODES_HOSTS="$SN_HOSTS" SIMNODES_SUBNET="$SN_SUBNET.0/24"
# SIMNODES_YIELD=1 adds mpi_yield_when_idle: the simulated nodes share this
# machine's cores while each believes it has them all, so ranks waiting in
# MPI spin on cores others need (4 ranks on 2 nodes of a 2-core VM, --steps
# 0:3, idle otherwise: 2-82 s a run spinning, 1.4-3.2 s yielding). Not the
# default: under stress-ng yielding ranks lose their cores to the load and
# Open MPI's TCP connects time out (the cli part: 4 of 8 runs failed
# yielding, 4 of 4 passed spinning). Real nodes have their own cores.
export SIMNODES_MPIRUN="$MPIEXEC --mca plm_rsh_agent $SELF --mca plm_rsh_no_tree_spawn 1 --mca oob_tcp_if_include $SN_SUBNET.0/24 --mca btl_tcp_if_include $SN_SUBNET.0/24 --mca oob_tcp_keepalive_time 10 --mca oob_tcp_keepalive_intvl 2 --mca oob_tcp_keepalive_probes 3 --oversubscribe${SIMNODES_YIELD:+ --mca mpi_yield_when_idle 1}"
[ "$(id -u)" -eq 0 ] && SIMNODES_MPIRUN="$SIMNODES_MPIRUN --allow-run-as-root"
"$@" <&0 &
child=$!
wait "$child"

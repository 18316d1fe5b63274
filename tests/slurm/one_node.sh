#!/usr/bin/env bash
# A one-node SLURM on this machine for the tests: munge, slurmctld and slurmd on localhost,
# the controller and the node this host, one partition with every CPU, process tracking
# that needs no cgroups. Its files (slurm.conf, state, logs) are under $DDPG_SLURM_DIR
# (default /tmp/ddpg-slurm), never /etc/slurm: a client finds it with SLURM_CONF=<dir>/slurm.conf.
#
#   tests/slurm/one_node.sh up      install (Debian's slurm-wlm and munge, as root) if need
#                                   be, start, wait until sinfo shows the node idle
#   tests/slurm/one_node.sh down    stop what `up` started (munge only if `up` started it)
#   tests/slurm/one_node.sh status  exit 0 if the node answers, else 1
#
# `up` exits 0 when the node is idle, 3 with one line saying why it cannot start here (not
# root, no apt-get, a daemon that would not come up); the tests then skip, or fail where
# DDPG_REQUIRE_SLURM=1 (CI).
set -uo pipefail
DIR=${DDPG_SLURM_DIR:-/tmp/ddpg-slurm}
CONF=$DIR/slurm.conf
export SLURM_CONF=$CONF

cannot() { echo "one-node SLURM not started: $*"; exit 3; }

node_state() { sinfo -h -N -o %t 2>/dev/null | head -1; }

install() {
  command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
    && command -v sbatch >/dev/null && return 0
  [ "$(id -u)" = 0 ] || cannot "slurmctld, slurmd or munged is not installed and this is not root"
  command -v apt-get >/dev/null || cannot "slurmctld, slurmd or munged is not installed and there is no apt-get"
  echo "installing slurm-wlm and munge (apt-get)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >"$DIR/apt.log" 2>&1 \
    || { apt-get update -qq >>"$DIR/apt.log" 2>&1 \
         && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >>"$DIR/apt.log" 2>&1; } \
    || cannot "apt-get install slurm-wlm munge failed (see $DIR/apt.log)"
}

start_munge() {
  if munge -n </dev/null >/dev/null 2>&1; then return 0; fi
  mkdir -p /run/munge /var/log/munge /var/lib/munge && chown munge:munge /run/munge /var/log/munge /var/lib/munge
  if [ ! -s /etc/munge/munge.key ]; then
    runuser -u munge -- mungekey --create >/dev/null 2>&1 || cannot "mungekey --create failed"
  fi
  runuser -u munge -- /usr/sbin/munged || cannot "munged would not start"
  touch "$DIR/started-munge"
  for _ in $(seq 50); do munge -n </dev/null >/dev/null 2>&1 && return 0; sleep 0.1; done
  cannot "munged started but does not answer"
}

write_conf() {
  local host node
  host=$(hostname -s)
  # the hardware slurmd itself reports (CPUs, sockets, cores, memory), so the node is not drained
  node=$(slurmd -C | head -1) || cannot "slurmd -C failed"
  mkdir -p "$DIR/state" "$DIR/spool"
  cat >"$CONF" <<EOF
# written by tests/slurm/one_node.sh: a one-node test cluster on $host
ClusterName=ddpg-test
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
MinJobAge=600
KillWait=30
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

up() {
  mkdir -p "$DIR"
  if [ -f "$CONF" ] && [ "$(node_state)" = idle ]; then echo "one-node SLURM already up ($CONF)"; return 0; fi
  install
  [ "$(id -u)" = 0 ] || cannot "starting slurmctld and slurmd needs root"
  start_munge
  write_conf
  slurmctld -f "$CONF" || cannot "slurmctld would not start (see $DIR/slurmctld.log)"
  slurmd -f "$CONF" || cannot "slurmd would not start (see $DIR/slurmd.log)"
  touch "$DIR/started-slurm"
  for _ in $(seq 120); do
    case "$(node_state)" in
      idle) echo "one-node SLURM up: $(sinfo --version), node $(hostname -s) idle, SLURM_CONF=$CONF"; return 0 ;;
      drain* | down*) scontrol update nodename="$(hostname -s)" state=resume >/dev/null 2>&1 ;;
    esac
    sleep 0.5
  done
  cannot "the node did not become idle in 60 s: $(sinfo -h -N -o '%t %E' 2>&1 | head -1)"
}

down() {
  [ -f "$DIR/started-slurm" ] || { echo "one-node SLURM: nothing started by up"; return 0; }
  for pidfile in "$DIR/slurmd.pid" "$DIR/slurmctld.pid"; do
    [ -f "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null
  done
  for _ in $(seq 50); do
    pgrep -f "slurm(ctld|d) -f $CONF" >/dev/null || break
    sleep 0.2
  done
  rm -f "$DIR/started-slurm"
  if [ -f "$DIR/started-munge" ]; then
    pkill -u munge munged 2>/dev/null
    rm -f "$DIR/started-munge"
  fi
  echo "one-node SLURM stopped"
}

case "${1:-}" in
  up) up ;;
  down) down ;;
  status) [ -f "$CONF" ] && [ "$(node_state)" = idle ] ;;
  *) echo "usage: $0 up|down|status"; exit 2 ;;
esac

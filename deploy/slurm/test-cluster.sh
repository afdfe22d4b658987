#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for trying `pdwlab slurm` for
# real: munge, slurmctld and slurmd run as root in the background, one
# partition `pdwlab` of this machine's CPUs, no cgroups (processes tracked
# through /proc), so that it also runs inside a container.
#
#   deploy/slurm/test-cluster.sh start   # installs slurm-wlm and munge if missing, starts
#   deploy/slurm/test-cluster.sh stop
#
# State and logs live under $PDWLAB_SLURM_DIR (default /tmp/pdwlab-slurm).
set -euo pipefail
DIR=${PDWLAB_SLURM_DIR:-/tmp/pdwlab-slurm}
CONF=/etc/slurm/slurm.conf

start() {
    if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
        SUDO=""
        [ "$(id -u)" -eq 0 ] || SUDO="sudo"
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq slurm-wlm munge >/dev/null 2>&1 || {
            $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq slurm-wlm munge >/dev/null
        }
    fi
    mkdir -p "$DIR"/{state,spool,log} /etc/slurm /etc/munge /run/munge /var/log/munge /var/lib/munge
    chmod 0700 /etc/munge /var/lib/munge /var/log/munge
    chmod 0755 /run/munge
    [ -s /etc/munge/munge.key ] || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    chmod 0400 /etc/munge/munge.key
    pgrep -x munged >/dev/null || munged --force
    local cpus host
    cpus=$(nproc)
    host=$(hostname -s)
    cat > "$CONF" <<CONF
ClusterName=pdwlab-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
# A task past its --time limit is signalled, then killed after KillWait.
KillWait=30
MinJobAge=600
SchedulerType=sched/backfill
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=pdwlab Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
    pgrep -x slurmctld >/dev/null || slurmctld
    pgrep -x slurmd >/dev/null || slurmd
    for _ in $(seq 1 60); do
        if sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
            echo "slurm is up: $(sinfo -h -o '%P %D nodes %c CPUs %t')"
            return 0
        fi
        scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true
        sleep 1
    done
    echo "slurm did not come up; logs in $DIR/log" >&2
    sinfo >&2 || true
    return 1
}

stop() {
    pkill -x slurmd || true
    pkill -x slurmctld || true
    echo "slurm stopped"
}

case "${1:-start}" in
    start) start ;;
    stop) stop ;;
    *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# A real one-node Slurm cluster on this machine, for countertop's Slurm tests and for trying
# the Slurm executor before a real cluster: munge, MariaDB with slurmdbd (so that `sacct`
# works), slurmctld and slurmd, started without systemd (as root: in a container, or with sudo).
#
#   eval "$(bash scripts/slurm-local.sh start)"   # installs what is missing, starts, prints
#                                                # export SLURM_CONF=<dir>/slurm.conf
#   bash scripts/slurm-local.sh status
#   bash scripts/slurm-local.sh stop              # ends exactly the daemons `start` started
#
# Everything lives under $COUNTERTOP_SLURM_DIR (default /tmp/countertop-slurm): slurm.conf,
# slurmdbd.conf, state, spool, logs, the database, the daemons' pids. Ports: $COUNTERTOP_SLURM_PORT
# (slurmctld, default 6817), +1 slurmd, +2 slurmdbd, +3 MariaDB (127.0.0.1 only).
set -euo pipefail
D="${COUNTERTOP_SLURM_DIR:-/tmp/countertop-slurm}"
PORT="${COUNTERTOP_SLURM_PORT:-6817}"
cmd="${1:-}"
log() { echo "slurm-local: $*" >&2; }

if [ "$(id -u)" -eq 0 ]; then SUDO=""; elif command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    log "needs root (or sudo) to install and start the daemons"; exit 1
fi

alive() { [ -n "$1" ] && kill -0 "$1" 2>/dev/null; }

stop() {
    [ -f "$D/pids" ] || { log "nothing started here ($D/pids missing)"; return 0; }
    # Reverse order: the node, the controller, the accounting daemon, the database, munge.
    for name in slurmd slurmctld slurmdbd mariadbd munged; do
        pid="$(awk -v n="$name" '$1 == n { print $2 }' "$D/pids")"
        alive "$pid" || continue
        $SUDO kill "$pid" 2>/dev/null || true
        for _ in $(seq 1 50); do alive "$pid" || break; sleep 0.2; done
        alive "$pid" && $SUDO kill -9 "$pid" 2>/dev/null || true
        log "stopped $name ($pid)"
    done
    rm -f "$D/pids"
}

wait_for() { # what, seconds, command...
    local what="$1" secs="$2"; shift 2
    for _ in $(seq 1 $((secs * 5))); do "$@" >/dev/null 2>&1 && return 0; sleep 0.2; done
    log "$what did not come up in ${secs}s; logs in $D/log"; return 1
}

start() {
    if [ -f "$D/pids" ] && alive "$(awk '$1 == "slurmd" { print $2 }' "$D/pids")"; then
        log "already running"; echo "export SLURM_CONF=$D/slurm.conf"; return 0
    fi
    local need=()
    for pair in slurmctld:slurm-wlm slurmd:slurm-wlm sbatch:slurm-client munged:munge slurmdbd:slurmdbd mariadbd:mariadb-server; do
        command -v "${pair%%:*}" >/dev/null 2>&1 || [ -x "/usr/sbin/${pair%%:*}" ] || need+=("${pair##*:}")
    done
    if [ "${#need[@]}" -gt 0 ]; then
        log "installing ${need[*]} (Debian packages)"
        export DEBIAN_FRONTEND=noninteractive
        $SUDO apt-get update -qq
        $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
    fi
    export PATH="/usr/sbin:$PATH"
    mkdir -p "$D"/{state,spool,log,db,run}
    : > "$D/pids.new"
    local host cpus mem
    host="$(hostname -s)"
    cpus="$(nproc)"
    mem="$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)"

    # munge: the one already running if it works, else ours.
    if ! (munge -n | unmunge) >/dev/null 2>&1; then
        if [ ! -s /etc/munge/munge.key ]; then
            $SUDO mkdir -p /etc/munge
            $SUDO dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
            $SUDO chown munge:munge /etc/munge/munge.key
            $SUDO chmod 400 /etc/munge/munge.key
        fi
        $SUDO mkdir -p /run/munge /var/log/munge /var/lib/munge
        $SUDO chown munge:munge /run/munge /var/log/munge /var/lib/munge
        $SUDO -u munge /usr/sbin/munged 2>/dev/null || su -s /bin/sh munge -c /usr/sbin/munged
        wait_for munged 10 sh -c 'munge -n | unmunge'
        echo "munged $(cat /run/munge/munged.pid)" >> "$D/pids.new"
    fi

    # MariaDB for the accounting daemon, on loopback only.
    local dbport=$((PORT + 3))
    if [ ! -d "$D/db/mysql" ]; then
        mariadb-install-db --user=root --datadir="$D/db" --auth-root-authentication-method=normal >"$D/log/mariadb-install.log" 2>&1
    fi
    mariadbd --user=root --datadir="$D/db" --socket="$D/run/mysql.sock" --bind-address=127.0.0.1 \
        --port="$dbport" --pid-file="$D/run/mariadb.pid" >"$D/log/mariadb.log" 2>&1 &
    wait_for MariaDB 30 mariadb --socket="$D/run/mysql.sock" -uroot -e "select 1"
    echo "mariadbd $(cat "$D/run/mariadb.pid")" >> "$D/pids.new"
    mariadb --socket="$D/run/mysql.sock" -uroot -e "CREATE DATABASE IF NOT EXISTS slurm_acct_db;
        CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'countertop';
        GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost'; FLUSH PRIVILEGES;"

    cat > "$D/slurmdbd.conf" <<EOF
AuthType=auth/munge
DbdHost=localhost
DbdPort=$((PORT + 2))
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$dbport
StorageUser=slurm
StoragePass=countertop
StorageLoc=slurm_acct_db
PidFile=$D/run/slurmdbd.pid
LogFile=$D/log/slurmdbd.log
EOF
    chmod 600 "$D/slurmdbd.conf"
    cat > "$D/slurm.conf" <<EOF
# A one-node cluster made by countertop's scripts/slurm-local.sh.
ClusterName=countertop
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/run/slurmctld.pid
SlurmdPidFile=$D/run/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStoragePort=$((PORT + 2))
JobAcctGatherType=jobacct_gather/linux
# Sample each task's memory every 2 s (the default 30 s misses short shards in sacct's MaxRSS).
JobAcctGatherFrequency=task=2
JobCompType=jobcomp/none
MinJobAge=300
# scancel sends SIGTERM, then SIGKILL after KillWait (default 30 s). A shard under SIGTERM
# finishes the stage it computes; 2 s here makes a cancelled shard of the tests a killed one.
KillWait=2
DependencyParameters=kill_invalid_depend
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
    export SLURM_CONF="$D/slurm.conf"
    slurmdbd
    wait_for slurmdbd 30 sacctmgr -n list cluster
    echo "slurmdbd $(cat "$D/run/slurmdbd.pid")" >> "$D/pids.new"
    sacctmgr -i add cluster countertop >/dev/null 2>&1 || true
    slurmctld
    wait_for slurmctld 30 scontrol ping
    echo "slurmctld $(cat "$D/run/slurmctld.pid")" >> "$D/pids.new"
    slurmd
    wait_for slurmd 30 sh -c "sinfo -h -o %t | grep -q idle"
    echo "slurmd $(cat "$D/run/slurmd.pid")" >> "$D/pids.new"
    mv "$D/pids.new" "$D/pids"
    log "a one-node cluster ($host, $cpus CPUs, $mem MB) is up; its config: $D/slurm.conf"
    echo "export SLURM_CONF=$D/slurm.conf"
}

case "$cmd" in
    start) trap 'stop_on_error' ERR; stop_on_error() { [ -f "$D/pids.new" ] && mv "$D/pids.new" "$D/pids"; stop; }; start ;;
    stop) stop ;;
    status) export SLURM_CONF="$D/slurm.conf"; sinfo; squeue ;;
    *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac

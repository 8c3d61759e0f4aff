#!/usr/bin/env bash
# A real single-node SLURM with job accounting, for testing jobs/ (Debian 12, root):
# munge, MariaDB + slurmdbd (so `sacct` answers), slurmctld and slurmd; one partition
# "debug" with this machine's cores and memory; MPI launch through PMIx (`srun --mpi=pmix`).
# ../shared/tools/local-slurm.sh plus accounting (that one has none, and sacct refuses).
#   tests/tools/local-slurm.sh          install if needed, configure, start, wait until idle
#   tests/tools/local-slurm.sh stop     stop the daemons it started
# No cgroup plugin: memory and CPU limits are not enforced, binding is off.
set -euo pipefail
daemons=(slurmd slurmctld slurmdbd mariadb munged)
if [ "${1:-}" = stop ]; then
  for d in "${daemons[@]}"; do
    p=$(cat "/run/local-slurm.$d.pid" 2>/dev/null || true)
    [ -n "$p" ] && kill "$p" 2>/dev/null || true
    rm -f "/run/local-slurm.$d.pid"
  done
  exit 0
fi
if ! command -v slurmctld >/dev/null || ! command -v slurmdbd >/dev/null || ! command -v mariadbd >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends slurm-wlm slurmdbd munge mariadb-server >/dev/null
fi
host=$(hostname); cpus=$(nproc); mem=$(( $(free -m | awk '/Mem:/{print $2}') - 1024 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge /run/mysqld
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
# A requeued job waits cred_expire seconds before it starts again (default 120):
# the requeue test needs seconds, not minutes.
AuthInfo=cred_expire=10
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
MpiDefault=pmix
ReturnToService=2
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
JobAcctGatherType=jobacct_gather/linux
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldPidFile=/run/local-slurm.slurmctld.pid
SlurmdPidFile=/run/local-slurm.slurmd.pid
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
cat > /etc/slurm/slurmdbd.conf <<CONF
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=slurm
StoragePass=slurm
StorageLoc=slurm_acct_db
LogFile=/var/log/slurm/slurmdbd.log
PidFile=/run/local-slurm.slurmdbd.pid
CONF
chmod 600 /etc/slurm/slurmdbd.conf
[ -s /etc/munge/munge.key ] || mungekey -c -f >/dev/null 2>&1 || /usr/sbin/create-munge-key -f >/dev/null
chown -R munge:munge /etc/munge /run/munge
if ! pgrep -x munged >/dev/null; then
  su -s /bin/sh munge -c "/usr/sbin/munged --pid-file=/run/munge/munged.pid"
  cp /run/munge/munged.pid /run/local-slurm.munged.pid 2>/dev/null || true
fi
wait_for() { for _ in $(seq 1 60); do eval "$1" >/dev/null 2>&1 && return 0; sleep 0.5; done; echo "local-slurm: $2 did not start; see /var/log/slurm/ and /var/log/mysql*" >&2; exit 1; }
if ! pgrep -x mariadbd >/dev/null; then
  chown mysql:mysql /run/mysqld
  [ -d /var/lib/mysql/mysql ] || mariadb-install-db --user=mysql >/dev/null
  (setsid /usr/sbin/mariadbd --user=mysql --pid-file=/run/mysqld/mariadbd.pid >/var/log/slurm/mariadb.log 2>&1 &)
  wait_for "mariadb -e 'select 1'" mariadb
  cp /run/mysqld/mariadbd.pid /run/local-slurm.mariadb.pid
fi
mariadb -e "CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'slurm'; GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';"
pgrep -x slurmdbd >/dev/null || slurmdbd
wait_for "sacctmgr -n list cluster" slurmdbd
sacctmgr -n list cluster format=cluster | grep -qw local || sacctmgr -i add cluster local >/dev/null
pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
# Jobs recovered from an earlier run's saved state (a run killed mid-test)
# would hold the node: cancel them, and allow their end (KillWait) below.
jobs=$(squeue -h -o %i 2>/dev/null || true)
[ -z "$jobs" ] || scancel $jobs 2>/dev/null || true
for _ in $(seq 1 120); do sinfo -h -o %T 2>/dev/null | grep -q idle && { sinfo; exit 0; }; sleep 1; done
echo "local-slurm: the node did not become idle; see /var/log/slurm/" >&2; exit 1

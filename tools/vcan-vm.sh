#!/usr/bin/env bash
# vcan-vm.sh CMD [ARGS...]
#
# Runs CMD as root inside a user-mode-linux guest whose kernel has SocketCAN,
# with virtual CAN interfaces up (vcan0 by default). For hosts whose kernel
# lacks CAN (AF_CAN unavailable, no vcan).
#
#   - The guest's root is the host's / over hostfs, read-only, so the host's
#     binaries, libraries and can-utils run unchanged. $PWD and the folders
#     in ROLLER_VM_RW are writable; /tmp is private to the guest.
#   - CMD's stdout, stderr and exit status come back; 125 means the VM itself
#     failed (missing packages, boot failure, timeout).
#   - Usable as a cargo runner:
#       CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=tools/vcan-vm.sh \
#         cargo test --release --features vcan-tests --test vcan
#
# Environment: ROLLER_VM_IFACES (comma list, default vcan0), ROLLER_VM_RW,
# ROLLER_VM_TIMEOUT (s, default 900), ROLLER_VM_MEM (default 1024M),
# ROLLER_VM_CPU (the host CPU the VM runs on; default the idlest of ours),
# ROLLER_VM_CACHE (default ~/.cache/roller-hil-vm).
#
# Needs: apt-get install user-mode-linux busybox-static gcc iproute2 (can-utils optional).
set -euo pipefail
[ "${1:-}" = -- ] && shift
fail() { echo "vcan-vm: $*" >&2; exit 125; }
[ $# -gt 0 ] || fail "usage: $0 CMD [ARGS...]"
for tool in linux.uml busybox cc ip; do
  command -v "$tool" >/dev/null || fail "missing $tool: apt-get install user-mode-linux busybox-static gcc iproute2"
done
cache=${ROLLER_VM_CACHE:-$HOME/.cache/roller-hil-vm}
mkdir -p "$cache"

# Pitfall 1: on CPUs with a large XSAVE area (AMX: 11008 bytes) UML 6.1 passes
# a too-small buffer to PTRACE_SETREGSET(NT_X86_XSTATE) and dies at boot with
# "ptrace set fp regs failed, errno = 14". This shim reads the full area and
# overlays UML's part, so the kernel gets a buffer of the size it expects.
shim=$cache/xstate-pad.so
if [ ! -f "$shim" ]; then
  cc -shared -fPIC -O2 -o "$shim.tmp" -x c - -ldl <<'C'
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <stdarg.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/uio.h>
long ptrace(enum __ptrace_request req, ...) {
    static long (*real)(int, pid_t, void *, void *);
    static unsigned char area[65536];
    va_list ap;
    va_start(ap, req);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    if (!real) real = dlsym(RTLD_NEXT, "ptrace");
    if (req != PTRACE_SETREGSET || (long)addr != NT_X86_XSTATE) return real(req, pid, addr, data);
    struct iovec *given = data, full = { area, sizeof area };
    if (real(PTRACE_GETREGSET, pid, addr, &full) < 0 || full.iov_len <= given->iov_len)
        return real(req, pid, addr, data);
    memcpy(area, given->iov_base, given->iov_len);
    return real(req, pid, addr, &full);
}
C
  mv "$shim.tmp" "$shim"
fi

job=$(mktemp -d -t roller-hil-vm.XXXXXX)   # shared with the guest over hostfs
trap 'rm -rf "$job"' EXIT
# The command, with our environment and working directory.
{
  export -p | grep -v '^declare -x ROLLER_VM_'
  printf 'cd -- %q || exit 125\nexec' "$PWD"
  printf ' %q' "$@"
  echo
} > "$job/cmd.sh"
{ echo "$job"; echo "$PWD"; for d in ${ROLLER_VM_RW:-}; do realpath "$d"; done; } > "$job/rw"
ifaces=$(echo "${ROLLER_VM_IFACES:-vcan0}" | tr ' ' ',')

cat > "$job/init" <<'SH'
#!/bin/sh
# PID 1 of the guest: the host's /bin/sh on the host's / (read-only).
export PATH=/usr/sbin:/usr/bin:/sbin:/bin
J=$ROLLER_VM_JOB
mount -t proc proc /proc
mount -t sysfs sys /sys
mods=/usr/lib/uml/modules/$(uname -r)/kernel
for m in drivers/net/can/dev/can-dev drivers/net/can/vcan net/can/can net/can/can-raw net/can/can-bcm net/can/can-gw; do
  busybox insmod "$mods/$m.ko" 2>/dev/null || true
done
rw=$(cat "$J/rw")   # before /tmp is covered by the guest's own tmpfs
for d in /tmp /run /var/tmp; do mount -t tmpfs -o mode=1777 tmpfs "$d"; done
IFS='
'
for d in $rw; do mkdir -p "$d"; mount -t hostfs -o "$d" hostfs "$d"; done
unset IFS
ip link set lo up
# vcan delivers through the per-CPU backlog (1000 frames by default); a burst
# after a VM stall can overflow it and lose frames before any socket sees
# them, so give it room.
echo 100000 > /proc/sys/net/core/netdev_max_backlog 2>/dev/null || true
# Pitfall 8: vcan hands every frame to the receivers in softirq context;
# when real-time tasks keep the one CPU busy the softirqs fall to
# ksoftirqd, an ordinary thread, and frames reach their sockets late in
# bursts: give every socket room for a burst. (Raising ksoftirqd above the
# real-time tasks was tried; the guest then hung now and then.)
# A capture may ask for 32 MiB (64 MiB held, ~87 000 frames of ~770 B
# truesize): all of a 5 s run at 5 kHz, even if it cannot read until the
# run is over.
echo 4194304 > /proc/sys/net/core/rmem_default 2>/dev/null || true
echo 67108864 > /proc/sys/net/core/rmem_max 2>/dev/null || true
# Pitfall 6: busybox ip cannot create vcan links; the host's iproute2 can.
for n in $(echo "$ROLLER_VM_IFACES" | tr , ' '); do
  ip link add dev "$n" type vcan && ip link set up "$n"
done
# Pitfall 3: the consoles turn \n into \r\n.
stty -opost </dev/tty0
stty -opost </dev/tty1
: > "$J/started"
bash -c 'set -o pipefail; { bash "$1" | cat >/dev/tty0; } 2>&1 | cat >/dev/tty1' sh "$J/cmd.sh" </dev/null
echo $? > "$J/rc"
sync
busybox poweroff -f
SH
chmod +x "$job/init"

# Pitfall 9: the guest's one vCPU is several host processes (the UML kernel
# and one per guest process) that hand the CPU to each other over ptrace at
# every guest system call. Left to float, each hand-off may wake an idle
# host CPU: on this VM host a guest getppid() took 83 us on an idle host and
# 54 us beside two busy loops, against 17-18 us with the whole VM on one host
# CPU; the rig tests' two 1 kHz peers stalled for 30-170 ms unpinned and for
# at most 9 ms pinned. So the VM runs on one CPU: ROLLER_VM_CPU, or the one
# of ours that was idlest over the last 0.3 s (a busy loop pinned elsewhere
# is then not shared; a floating one is moved off by the host's balancer).
pick_cpu() {
  local allowed a b
  allowed=$(awk '/^Cpus_allowed_list:/ {
      n = split($2, r, ","); for (i = 1; i <= n; i++) {
        m = split(r[i], e, "-"); for (c = e[1]; c <= (m > 1 ? e[2] : e[1]); c++) printf "%d ", c } }' /proc/self/status)
  a=$(grep '^cpu[0-9]' /proc/stat)
  sleep 0.3
  b=$(grep '^cpu[0-9]' /proc/stat)
  # Idle + iowait jiffies gained per CPU; the largest gain among ours wins.
  printf '%s\n%s\n' "$a" "$b" | awk -v ok=" $allowed" '
    { c = substr($1, 4) + 0; idle = $5 + $6
      if (c in first) { if (index(ok, " " c " ") && (best == "" || idle - first[c] > most)) { best = c; most = idle - first[c] } }
      else first[c] = idle }
    END { print best }'
}
pin=()
if command -v taskset >/dev/null; then
  cpu=${ROLLER_VM_CPU:-$(pick_cpu)}
  # A CPU that the affinity mask lists but a cpuset forbids would fail the
  # boot itself: try it first, and float rather than fail.
  if [ -n "$cpu" ] && taskset -c "$cpu" true 2>/dev/null; then
    pin=(taskset -c "$cpu")
    echo "vcan-vm: the VM runs on host CPU $cpu" >&2
  else
    echo "vcan-vm: could not pin the VM to a host CPU (${cpu:-none found}); it floats" >&2
  fi
fi

# Pitfall 2: UML sets O_NONBLOCK on the descriptors it is given, which would
# break the caller's pipes afterwards: give it FIFOs and copy them out.
# Pitfall 4: UML runs in its own process group; forward signals, bound the run.
# Pitfall 7: now and then (seen right after a large build) the guest dies
# while booting, before it runs anything ("Failed to initialize ubd device
# 0"); such a boot is retried, a run that started is never repeated.
for attempt in 1 2 3; do
  rm -f "$job/out" "$job/err"
  mkfifo "$job/out" "$job/err"
  cat "$job/out" & out_pid=$!
  cat "$job/err" >&2 & err_pid=$!
  "${pin[@]}" timeout -k 5 "${ROLLER_VM_TIMEOUT:-900}" env LD_PRELOAD="$shim" linux.uml \
    mem="${ROLLER_VM_MEM:-1024M}" uml_dir="$job" umid=vm quiet \
    root=/dev/root rootfstype=hostfs rootflags=/ ro init="$job/init" \
    ROLLER_VM_JOB="$job" ROLLER_VM_IFACES="$ifaces" \
    con=null ssl=null con0=null,fd:1 con1=null,fd:3 con2=null,fd:4 console=tty2 \
    </dev/null >"$job/out" 3>"$job/err" 4>"$job/kernel.log" 2>&4 &
  vm=$!
  trap 'kill "$vm" 2>/dev/null || :' INT TERM HUP
  while kill -0 "$vm" 2>/dev/null; do wait "$vm" || :; done
  wait "$out_pid" "$err_pid" || :
  [ -e "$job/started" ] && break
  echo "vcan-vm: the guest died while booting (attempt $attempt); retrying" >&2
  rm -rf "$job/vm"
  sleep 1
done
if [ -s "$job/rc" ]; then exit "$(cat "$job/rc")"; fi
echo "vcan-vm: the VM gave no exit status (timeout or crash); kernel log:" >&2
tail -n 20 "$job/kernel.log" >&2
exit 125

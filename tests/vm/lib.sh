# shellcheck shell=bash
# tests/vm/lib.sh: boot a qemu (TCG) VM with a Debian PREEMPT_RT kernel, the host root shared
# read-only over 9p and a busybox initramfs, run one command inside, and return its status.
#
# Sourced by tests/vm/run-vcan (and by the systemd test of issue 7). Functions:
#   vm_ensure_packages          install qemu, busybox-static, cpio, can-utils, rt-tests if missing
#   vm_ensure_kernel            download + unpack the newest linux-image-6.1.0-*-rt-amd64-unsigned
#                               into $VM_CACHE (kept between runs); sets VM_KVER, VM_KROOT
#   vm_build_initramfs MODE OUT build the initramfs (MODE = chroot | systemd) into file OUT
#   vm_write_command DIR ARGS.. write DIR/cmd.sh that sets up vcan0/vcan1 and runs ARGS
#   vm_boot MODE DIR            boot, run DIR/cmd.sh, print the console, return the status
#   vm_run MODE ARGS..          all of the above in a fresh results dir
# Settings (environment): VM_CACHE, VM_TIMEOUT_S (default 600), VM_MEM_MB (1024), VM_SMP (2),
#   VM_KEEP_RESULTS=1 (keep the results dir), VM_SYSTEMD_UNITS (dir of extra units, systemd mode),
#   VM_VERBOSE=1 (kernel messages on the console).

VM_CACHE=${VM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/tdcim-vm}
VM_TIMEOUT_S=${VM_TIMEOUT_S:-600}
VM_MEM_MB=${VM_MEM_MB:-1024}
VM_SMP=${VM_SMP:-2}
VM_MARKER=VM-EXIT

# Modules loaded in the initramfs, in this order (paths under lib/modules/<kver>/kernel/).
# can-bcm: the broadcast manager, which standard user-space CAN tools (python-can's
# cyclic send, bcmserver) open; init.sh fails the VM if any insmod fails.
VM_MODULES=(
    drivers/virtio/virtio.ko
    drivers/virtio/virtio_ring.ko
    drivers/virtio/virtio_pci_legacy_dev.ko
    drivers/virtio/virtio_pci_modern_dev.ko
    drivers/virtio/virtio_pci.ko
    fs/netfs/netfs.ko
    fs/fscache/fscache.ko
    net/9p/9pnet.ko
    net/9p/9pnet_virtio.ko
    fs/9p/9p.ko
    net/can/can.ko
    net/can/can-raw.ko
    net/can/can-bcm.ko
    drivers/net/can/dev/can-dev.ko
    drivers/net/can/vcan.ko
    net/can/can-gw.ko
)
VM_MODULES_SYSTEMD=(fs/overlayfs/overlay.ko)

vm_log() { printf '[vm] %s\n' "$*" >&2; }
vm_die() {
    printf '[vm] ERROR: %s\n' "$*" >&2
    exit 2
}

_vm_apt() {
    DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 -q "$@"
}

# Installs the host tools the VM needs, only when a command is missing.
vm_ensure_packages() {
    local missing=() pair cmd pkg
    for pair in qemu-system-x86_64:qemu-system-x86 /bin/busybox:busybox-static cpio:cpio \
        candump:can-utils cyclictest:rt-tests /usr/sbin/ip:iproute2 python3:python3 \
        stdbuf:coreutils; do
        cmd=${pair%%:*}
        pkg=${pair#*:}
        if [[ $cmd == /* ]]; then
            [[ -x $cmd ]] || missing+=("$pkg")
        else
            command -v "$cmd" >/dev/null 2>&1 || missing+=("$pkg")
        fi
    done
    [[ ${#missing[@]} -eq 0 ]] && return 0
    vm_log "installing ${missing[*]}"
    # --no-install-recommends keeps qemu's install small (no GUI, no firmware extras).
    if ! _vm_apt install -y --no-install-recommends "${missing[@]}"; then
        _vm_apt update
        _vm_apt install -y --no-install-recommends "${missing[@]}" || vm_die "apt-get install ${missing[*]} failed"
    fi
}

# Newest linux-image-6.1.0-<N>-rt-amd64-unsigned known to apt (by ABI number N).
_vm_newest_kernel_pkg() {
    apt-cache search --names-only '^linux-image-6\.1\.0-[0-9]+-rt-amd64-unsigned$' 2>/dev/null |
        awk '{print $1}' | sort -t- -k4,4n | tail -n1
}

# Makes sure an unpacked RT kernel is in the cache; sets VM_KVER and VM_KROOT.
vm_ensure_kernel() {
    mkdir -p "$VM_CACHE"
    local pkg
    pkg=$(_vm_newest_kernel_pkg)
    if [[ -z $pkg ]]; then
        vm_log "no RT kernel package in the apt lists: apt-get update"
        _vm_apt update >&2 || true
        pkg=$(_vm_newest_kernel_pkg)
    fi
    if [[ -z $pkg ]]; then
        # Offline: fall back to whatever kernel is already cached.
        pkg=$(find "$VM_CACHE" -maxdepth 1 -name 'linux-image-*' -type d -printf '%f\n' | sort -V | tail -n1)
        [[ -n $pkg ]] || vm_die "cannot find linux-image-6.1.0-*-rt-amd64-unsigned (apt-cache) and none is cached"
        vm_log "apt knows no RT kernel; using cached $pkg"
    fi
    VM_KROOT=$VM_CACHE/$pkg
    if [[ ! -f $VM_KROOT/.complete ]]; then
        vm_log "downloading $pkg into $VM_CACHE"
        local tmp
        tmp=$(mktemp -d "$VM_CACHE/dl.XXXXXX")
        chmod 755 "$tmp" # apt-get download drops privileges to _apt
        (cd "$tmp" && _vm_apt download "$pkg" >&2) || {
            rm -rf "$tmp"
            vm_die "apt-get download $pkg failed"
        }
        mkdir -p "$tmp/root"
        dpkg -x "$tmp"/*.deb "$tmp/root" || vm_die "dpkg -x failed"
        rm -rf "$VM_KROOT"
        mv "$tmp/root" "$VM_KROOT"
        rm -rf "$tmp"
        touch "$VM_KROOT/.complete"
    fi
    VM_KVER=$(find "$VM_KROOT/lib/modules" -mindepth 1 -maxdepth 1 -type d -printf '%f\n' | head -n1)
    [[ -n $VM_KVER && -f $VM_KROOT/boot/vmlinuz-$VM_KVER ]] || vm_die "bad kernel tree in $VM_KROOT"
}

# vm_build_initramfs MODE OUT: busybox, the modules, and an init for MODE (chroot | systemd).
vm_build_initramfs() {
    local mode=$1 out=$2 dir m src
    dir=$(mktemp -d)
    mkdir -p "$dir"/{bin,proc,sys,dev,host,tmp,modules,lower,rw,newroot,out}
    cp /bin/busybox "$dir/bin/busybox"
    local modules=("${VM_MODULES[@]}")
    [[ $mode == systemd ]] && modules+=("${VM_MODULES_SYSTEMD[@]}")
    : >"$dir/modules.order"
    for m in "${modules[@]}"; do
        src=$VM_KROOT/lib/modules/$VM_KVER/kernel/$m
        if [[ -f $src ]]; then
            cp "$src" "$dir/modules/"
        elif [[ -f $src.xz ]]; then
            xz -dc "$src.xz" >"$dir/modules/$(basename "$m")"
        else
            vm_die "module $m not in $VM_KROOT"
        fi
        basename "$m" >>"$dir/modules.order"
    done
    sed -e "s/@MODE@/$mode/" -e "s|@REPO@|$VM_REPO_DIR|" "$VM_LIB_DIR/init.sh" >"$dir/init"
    chmod +x "$dir/init"
    (cd "$dir" && find . | cpio -o -H newc --quiet | gzip -1) >"$out"
    rm -rf "$dir"
}

# vm_write_command DIR ARGS...: DIR/cmd.sh runs ARGS in the host's current directory after
# creating vcan0 and vcan1, writes the status to DIR/rc and prints the marker line.
vm_write_command() {
    local dir=$1
    shift
    local quoted
    quoted=$(printf '%q ' "$@")
    cat >"$dir/cmd.sh" <<EOF
#!/bin/bash
# Generated by tests/vm/lib.sh: runs inside the VM.
out=\$(dirname "\$0")
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/root TDCIM_VCAN=1 TDCIM_IN_VM=1 TERM=dumb TDCIM_VM_ARTIFACTS=\$out
ip link set lo up 2>/dev/null
for dev in vcan0 vcan1; do
    ip link show "\$dev" >/dev/null 2>&1 || ip link add dev "\$dev" type vcan
    ip link set "\$dev" up
done
cd $(printf '%q' "$PWD") 2>/dev/null || cd /
start_ns=\$(date +%s%N)
$quoted
rc=\$?
echo "VM-CMD-SECONDS=\$(( (\$(date +%s%N) - start_ns) / 1000000 ))e-3"
echo "\$rc" > "\$out/rc"
sync
echo "$VM_MARKER=\$rc"
EOF
    chmod +x "$dir/cmd.sh"
}

# vm_boot MODE DIR: boots the VM with DIR as the writable results share; echoes the console
# (CRs stripped) and returns the command's status (99 when no status came back).
vm_boot() {
    local mode=$1 dir=$2 initrd append rc
    initrd=$dir/initrd.cpio.gz
    vm_build_initramfs "$mode" "$initrd"
    append="console=ttyS0 panic=-1 tdcim_mode=$mode"
    [[ ${VM_VERBOSE:-0} == 1 ]] || append+=" quiet loglevel=3"
    [[ $mode == systemd ]] && append+=" systemd.unit=tdcim-vm.target systemd.show_status=0"
    rm -f "$dir/rc"
    local t0 t1
    t0=$(date +%s%N)
    # The emulated clock runs only as fast as qemu gets CPU: on a loaded host the guest's
    # periodic work (SYNC, TPDOs) falls whole periods behind. qemu gets a larger CPU share
    # (nice -10, when permitted; never a real-time class, which would starve the host).
    local nice=()
    if [[ ${VM_NICE:-1} == 1 ]] && nice -n -10 true 2>/dev/null; then
        nice=(nice -n -10)
    fi
    # (-icount, a guest clock that counts instructions, was tried: single-threaded TCG made
    # the suite 3x slower and no more robust.)
    timeout --foreground -k 10 "$VM_TIMEOUT_S" "${nice[@]}" qemu-system-x86_64 -accel tcg,thread=multi \
        -m "$VM_MEM_MB" -smp "$VM_SMP" -display none -monitor none -serial stdio \
        -no-reboot -net none \
        -kernel "$VM_KROOT/boot/vmlinuz-$VM_KVER" -initrd "$initrd" -append "$append" \
        -fsdev local,id=h,path=/,security_model=none,readonly=on,multidevs=remap \
        -device virtio-9p-pci,fsdev=h,mount_tag=hostroot \
        -fsdev "local,id=o,path=$dir,security_model=none" \
        -device virtio-9p-pci,fsdev=o,mount_tag=out \
        -fsdev "local,id=r,path=$VM_REPO_DIR,security_model=none,readonly=on,multidevs=remap" \
        -device virtio-9p-pci,fsdev=r,mount_tag=repo \
        </dev/null 2>&1 | sed -u 's/\r$//' | tee "$dir/console.log"
    rc=${PIPESTATUS[0]}
    t1=$(date +%s%N)
    vm_log "qemu exited with $rc after $(((t1 - t0) / 1000000)) ms"
    if [[ $rc == 124 || $rc == 137 ]]; then
        vm_log "TIMEOUT after ${VM_TIMEOUT_S}s"
    fi
    if [[ -s $dir/rc ]]; then
        rc=$(tr -dc '0-9' <"$dir/rc")
    elif grep -q "^$VM_MARKER=" "$dir/console.log"; then
        rc=$(sed -n "s/^$VM_MARKER=\([0-9]*\).*/\1/p" "$dir/console.log" | tail -n1)
    else
        vm_log "no exit status came back from the VM"
        rc=99
    fi
    return "${rc:-99}"
}

# vm_run MODE ARGS...: the whole round trip. Returns the command's status.
vm_run() {
    local mode=$1
    shift
    vm_ensure_packages
    vm_ensure_kernel
    vm_log "kernel $VM_KVER ($VM_KROOT)"
    local dir rc=0
    dir=$(mktemp -d "${TMPDIR:-/tmp}/tdcim-vm.XXXXXX")
    vm_write_command "$dir" "$@"
    if [[ $mode == systemd ]]; then
        _vm_systemd_units "$dir"
    fi
    vm_boot "$mode" "$dir" || rc=$?
    if [[ ${VM_KEEP_RESULTS:-0} == 1 ]]; then
        vm_log "results kept in $dir"
    else
        rm -rf "$dir"
    fi
    return "$rc"
}

# Units for systemd mode: a target that pulls in only the test, and a oneshot running cmd.sh
# that powers the VM off when it ends. Extra units from $VM_SYSTEMD_UNITS are copied too.
_vm_systemd_units() {
    local dir=$1
    mkdir -p "$dir/units"
    cat >"$dir/units/tdcim-vm.target" <<'EOF'
[Unit]
Description=tdcim VM test target
Requires=basic.target tdcim-vm-test.service
After=basic.target
AllowIsolate=yes
EOF
    cat >"$dir/units/tdcim-vm-test.service" <<'EOF'
[Unit]
Description=tdcim VM test command
After=basic.target
[Service]
Type=oneshot
ExecStart=/bin/bash /vm-out/cmd.sh
StandardOutput=journal+console
StandardError=journal+console
SuccessAction=poweroff-force
FailureAction=poweroff-force
TimeoutStartSec=infinity
EOF
    if [[ -n ${VM_SYSTEMD_UNITS:-} ]]; then
        cp -r "$VM_SYSTEMD_UNITS"/. "$dir/units/"
    fi
}

VM_LIB_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# The checkout, shared on its own too: in chroot mode the guest mounts fresh tmpfs on /tmp,
# /run and /dev/shm, which would hide a checkout under them (a CI clone in /tmp).
VM_REPO_DIR=$(cd "$VM_LIB_DIR/../.." && pwd)
case $VM_REPO_DIR in
*[[:space:]\|\&,]*) vm_die "the checkout's path must not contain spaces, '|', '&' or ',': $VM_REPO_DIR" ;;
esac

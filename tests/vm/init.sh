#!/bin/busybox sh
# tests/vm/init.sh: /init of the VM's initramfs (busybox). @MODE@ is replaced by lib.sh:
#   chroot  - host root read-only at /host, tmpfs on /tmp /run /dev/shm, results share at
#             /tmp/vm-out, runs /tmp/vm-out/cmd.sh in a chroot, powers off.
#   systemd - host root read-only under a tmpfs overlay, results share at /vm-out, the units
#             from /vm-out/units installed, switch_root to systemd (the unit powers off).
/bin/busybox mkdir -p /sbin /usr/bin /usr/sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin
mode=@MODE@

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

fail() {
    echo "VM-INIT-ERROR: $*"
    echo "VM-EXIT=98"
    poweroff -f
}

while read -r module; do
    insmod "/modules/$module" || fail "insmod $module"
done </modules.order

ninep="trans=virtio,version=9p2000.L,msize=262144"

if [ "$mode" = chroot ]; then
    mount -t 9p -o "$ninep,ro" hostroot /host || fail "mount host root"
    mount --bind /proc /host/proc
    mount --bind /sys /host/sys
    mount --bind /dev /host/dev
    mkdir -p /host/dev/shm /host/dev/pts
    # devtmpfs lacks the links udev would make; bash process substitution needs /dev/fd.
    ln -sf /proc/self/fd /host/dev/fd
    ln -sf /proc/self/fd/0 /host/dev/stdin
    ln -sf /proc/self/fd/1 /host/dev/stdout
    ln -sf /proc/self/fd/2 /host/dev/stderr
    mount -t tmpfs -o mode=1777 tmpfs /host/dev/shm
    mount -t devpts devpts /host/dev/pts
    mount -t tmpfs -o mode=1777 tmpfs /host/tmp
    mount -t tmpfs -o mode=755 tmpfs /host/run
    mkdir -p /host/tmp/vm-out
    mount -t 9p -o "$ninep" out /host/tmp/vm-out || fail "mount results share"
    # A checkout under one of the fresh tmpfs mounts (a CI clone in /tmp) comes from its own
    # share; anywhere else the host root already shows it.
    case "@REPO@" in
    /tmp/* | /run/* | /dev/shm/*)
        mkdir -p "/host@REPO@"
        mount -t 9p -o "$ninep,ro" repo "/host@REPO@" || fail "mount the checkout"
        ;;
    esac
    chroot /host /bin/bash /tmp/vm-out/cmd.sh </dev/null >/dev/console 2>&1
    sync
    umount /host/tmp/vm-out
    poweroff -f
fi

# systemd mode
mount -t 9p -o "$ninep,ro" hostroot /lower || fail "mount host root"
mount -t tmpfs -o mode=755 tmpfs /rw
mkdir -p /rw/upper /rw/work
mount -t overlay overlay -o lowerdir=/lower,upperdir=/rw/upper,workdir=/rw/work /newroot ||
    fail "mount overlay"
mkdir -p /newroot/vm-out
mount -t 9p -o "$ninep" out /newroot/vm-out || fail "mount results share"
units=/newroot/etc/systemd/system
mkdir -p "$units"
cp /newroot/vm-out/units/* "$units/"
# Walking the 9p-shared root is slow under TCG and not what the tests are about: mask units
# that do it; a test that needs tmpfiles runs `systemd-tmpfiles --create <file>` itself.
for unit in systemd-tmpfiles-setup.service systemd-tmpfiles-setup-dev.service \
    systemd-tmpfiles-clean.timer man-db.timer apt-daily.timer apt-daily-upgrade.timer \
    e2scrub_all.timer systemd-update-utmp.service systemd-journal-flush.service \
    ldconfig.service; do
    ln -sf /dev/null "$units/$unit"
done
# The overlay's machine-id must be writable and unique per boot.
: >/newroot/etc/machine-id
umount /proc /sys
exec switch_root /newroot /lib/systemd/systemd

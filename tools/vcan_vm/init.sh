#!/bin/busybox sh
# PID 1 of the tools/vcan-vm initramfs (busybox). Built into the initramfs by tools/vcan-vm;
# editing this file changes the initramfs cache key, so the next run rebuilds it.
#
# Ports: ttyS0 = kernel console + "@@VCANVM ..." marker lines, ttyS1 = command stdout,
# ttyS2 = command stderr. Per-run settings come from the writable 9p share "ctl" (vm.conf, cmd.sh);
# the exit status goes back as ctl/status and as an "@@VCANVM EXIT <n>" marker.
/bin/busybox mkdir -p /proc /sys /dev /ctl /newroot /sbin /usr/bin /usr/sbin /tmp
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev 2>/dev/null
CON=/dev/ttyS0
exec </dev/null >$CON 2>&1
say() { echo "@@VCANVM $*" >$CON; }
die() {
    say "FAIL $*"
    [ -d /ctl/. ] && echo "$*" >/ctl/error 2>/dev/null
    sync
    poweroff -f
    sleep 5
    exit 1
}
say BOOT

# Modules in dependency order (computed on the host from each .ko's modinfo "depends=").
for m in $(cat /modules.order); do
    insmod "/lib/modules/$m.ko" || die "insmod $m"
done

P9="trans=virtio,version=9p2000.L,msize=512000"
mount -t 9p -o "$P9" ctl /ctl || die "mount 9p ctl"
. /ctl/vm.conf || die "read ctl/vm.conf"

hostname vcan-vm
ip link set lo up || die "ip link set lo up"
for i in $VCAN_IFACES; do
    ip link add dev "$i" type vcan || die "ip link add $i type vcan"
    ip link set up "$i" || die "ip link set up $i"
done

R=/newroot
mount -t 9p -o "$P9,ro,cache=loose" hostroot $R || die "mount 9p host root"
mount -t proc proc $R/proc || die "mount proc in root"
mount -t sysfs sysfs $R/sys || die "mount sys in root"
mount -t devtmpfs devtmpfs $R/dev || die "mount dev in root"
mkdir -p $R/dev/pts $R/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts $R/dev/pts
mount -t tmpfs -o mode=1777 shm $R/dev/shm || die "mount /dev/shm"
mount -t tmpfs -o mode=1777 tmp $R/tmp || die "mount /tmp"
mount -t tmpfs -o mode=0755 run $R/run 2>/dev/null
if [ -n "$SHARE" ]; then
    mkdir -p "$R$SHARE" 2>/dev/null
    mount -t 9p -o "$P9" share "$R$SHARE" || die "mount 9p share at $SHARE"
fi

W=$R/tmp/.vcanvm
mkdir -p $W $R/tmp/home
cp /ctl/cmd.sh $W/cmd.sh || die "copy cmd.sh"
mkfifo $W/out $W/err || die "mkfifo"
stty -F /dev/ttyS1 raw -echo 2>/dev/null
stty -F /dev/ttyS2 raw -echo 2>/dev/null
cat $W/out >/dev/ttyS1 &
P1=$!
cat $W/err >/dev/ttyS2 &
P2=$!

say START
env -i chroot $R /bin/sh /tmp/.vcanvm/cmd.sh <$R/dev/null >$W/out 2>$W/err
RC=$?

# The readers end when the last writer closes; a daemon left behind by the command must not hang us.
( sleep 3; kill $P1 $P2 ) 2>/dev/null &
K=$!
wait $P1 $P2 2>/dev/null
kill $K 2>/dev/null
echo "$RC" >/ctl/status
sync
[ -n "$SHARE" ] && umount "$R$SHARE" 2>/dev/null
umount /ctl 2>/dev/null
say "EXIT $RC"
poweroff -f
sleep 5

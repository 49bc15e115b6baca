#!/bin/sh
# Installs rtcd on this control PC: run as root from the repository, after
#   cargo build --release --workspace
# The binaries go to $PREFIX/bin (default /usr/local/bin) from $BIN_DIR (default
# target/release); an existing /etc/rtcd/*.toml or /etc/iceoryx2/iceoryx2.toml is kept.
# Running it again upgrades the binaries and the units.
set -eu
PREFIX=${PREFIX:-/usr/local}
BIN_DIR=${BIN_DIR:-target/release}
cd "$(dirname "$0")/.."

for b in rtcd rtcd-actuator rtcd-plant rtcd-bench rtcd-lab rtcd-latency rtcd-bridge; do
  [ -x "$BIN_DIR/$b" ] || { echo "install.sh: $BIN_DIR/$b missing: run 'cargo build --release --workspace' first" >&2; exit 66; }
done
for b in rtcd rtcd-actuator rtcd-plant rtcd-bench rtcd-lab rtcd-latency rtcd-bridge; do
  install -m 0755 "$BIN_DIR/$b" "$PREFIX/bin/$b"
done

# One user owns the channels: the daemon, the drives and the simulated plants all run as rtcd.
if ! id -u rtcd >/dev/null 2>&1; then
  useradd --system --user-group --home-dir /var/lib/rtcd --no-create-home \
    --shell /usr/sbin/nologin rtcd
fi
# The state folder (traces, status) exists before the first unit starts, whichever it is.
install -d -o rtcd -g rtcd -m 0750 /var/lib/rtcd

install -d -m 0755 /etc/rtcd /etc/iceoryx2
[ -e /etc/rtcd/rtcd.toml ] || install -m 0640 -g rtcd config/rtcd.toml /etc/rtcd/rtcd.toml
[ -e /etc/rtcd/bench.toml ] || install -m 0640 -g rtcd config/bench.toml /etc/rtcd/bench.toml
# The bridge's example (the control PC's side); its unit is installed, not enabled.
[ -e /etc/rtcd/bridge.toml ] || install -m 0640 -g rtcd config/bridge-a.toml /etc/rtcd/bridge.toml
[ -e /etc/iceoryx2/iceoryx2.toml ] || install -m 0644 packaging/iceoryx2.toml /etc/iceoryx2/iceoryx2.toml

install -m 0644 packaging/tmpfiles.d/rtcd.conf /etc/tmpfiles.d/rtcd.conf
systemd-tmpfiles --create /etc/tmpfiles.d/rtcd.conf
install -m 0644 packaging/systemd/rtcd.service packaging/systemd/rtcd-actuator@.service \
  packaging/systemd/rtcd-plant.service packaging/systemd/rtcd-bridge.service /etc/systemd/system/
install -D -m 0644 README.md /usr/share/doc/rtcd/README.md
install -m 0644 docs/bridge.md /usr/share/doc/rtcd/bridge.md
systemctl daemon-reload
echo "rtcd installed: $PREFIX/bin/rtcd, /etc/rtcd/rtcd.toml, /etc/systemd/system/rtcd*.service"

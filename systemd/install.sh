#!/bin/sh
# Install edge-app as a systemd service on the robot's computer.
#
#   sudo systemd/install.sh            install from this checkout and start the service
#   systemd/install.sh --root DIR      only lay the files out under DIR (packaging, tests):
#                                      no user, no pip, no udevadm/systemctl
#
# What it does: system user "edge-app" in the video and plugdev groups; a venv in
# /opt/edge-app/venv with this package; /etc/edge-app/config.yaml from the documented example
# (kept if present); the unit in /etc/systemd/system; the camera udev rules
# (systemd/99-edge-app-cameras.rules) when present; then daemon-reload and enable --now.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
root=""
if [ "${1:-}" = "--root" ]; then
    [ -n "${2:-}" ] || { echo "install.sh: --root needs a folder" >&2; exit 2; }
    root=$2
elif [ -n "${1:-}" ]; then
    echo "usage: install.sh [--root DIR]" >&2
    exit 2
fi

if [ -z "$root" ] && [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root (sudo), or use --root DIR to only lay out the files" >&2
    exit 1
fi

prefix="$root/opt/edge-app"
etc="$root/etc"

if [ -z "$root" ]; then
    getent group plugdev >/dev/null || groupadd --system plugdev
    getent group video >/dev/null || groupadd --system video
    if ! id edge-app >/dev/null 2>&1; then
        useradd --system --no-create-home --home-dir /var/lib/edge-app \
            --shell /usr/sbin/nologin --user-group --groups video,plugdev edge-app
    else
        usermod -a -G video,plugdev edge-app
    fi
fi

install -d -m 0755 "$prefix" "$etc/edge-app" "$etc/systemd/system" "$etc/udev/rules.d"
install -m 0644 "$repo/README.md" "$prefix/README.md"
if [ -z "$root" ]; then
    python3 -m venv "$prefix/venv"
    "$prefix/venv/bin/pip" install --quiet "$repo"
fi

if [ ! -e "$etc/edge-app/config.yaml" ]; then
    sed -e 's|^\(  uri: \)"replay:".*|\1"oak:"  # the robot camera (openni2: for PrimeSense/Orbbec)|' \
        -e 's|^\(  console: \)true.*|\1false|' \
        "$repo/config/edge-app.example.yaml" > "$etc/edge-app/config.yaml"
    chmod 0640 "$etc/edge-app/config.yaml"
    [ -n "$root" ] || chgrp edge-app "$etc/edge-app/config.yaml"
    echo "install.sh: wrote $etc/edge-app/config.yaml; edit source, events and rules"
fi
if [ -z "$root" ]; then
    "$prefix/venv/bin/edge-app" config check "$etc/edge-app/config.yaml"
fi

install -m 0644 "$here/edge-app.service" "$etc/systemd/system/edge-app.service"
if [ -f "$here/99-edge-app-cameras.rules" ]; then
    install -m 0644 "$here/99-edge-app-cameras.rules" "$etc/udev/rules.d/99-edge-app-cameras.rules"
    if [ -z "$root" ] && command -v udevadm >/dev/null; then
        udevadm control --reload-rules && udevadm trigger --subsystem-match=usb
    fi
fi

if [ -z "$root" ]; then
    systemctl daemon-reload
    systemctl enable --now edge-app.service
    echo "install.sh: edge-app installed and started; see: journalctl -u edge-app -f"
else
    echo "install.sh: files laid out under $root"
fi

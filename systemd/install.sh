#!/bin/sh
# Install edge-app as a systemd service on the robot's computer.
#
#   sudo systemd/install.sh --source oak:        install for this camera and start the service
#   sudo systemd/install.sh                      the source of an existing config, or asked for
#   systemd/install.sh --root DIR [--venv VENV] --source URI
#                                                only lay the files out under DIR (packaging,
#                                                tests): no user, no pip, no udevadm/systemctl
#
# --source URI: the camera (oak:[MXID], openni2:[SERIAL]) or a recording (replay:FILE.mcap,
#   openni2:FILE.oni, dataset:DIR); it picks the pip extra the venv needs ([oak]: depthai,
#   [openni2]: the OpenNI2 bindings, whose C library is the Debian package libopenni2-0) and is
#   written into a new config. Without it the existing config's source is used, or, on a
#   terminal, asked for.
# --venv VENV: use this existing virtual environment (linked as /opt/edge-app/venv) instead of
#   creating one.
#
# What it does: system user "edge-app" in the video and plugdev groups; a venv in
# /opt/edge-app/venv with this package and the source's extra; /etc/edge-app/config.yaml from
# the documented example (kept if present); 'edge-app config check' on it, run in the service's
# working folder /var/lib/edge-app (the install stops here when it fails: a service that
# cannot start is not enabled); the unit in /etc/systemd/system; the camera udev rules
# (systemd/99-edge-app-cameras.rules) when present; then daemon-reload and enable --now.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
root=""
source=""
venv_from=""
usage="usage: install.sh [--source URI] [--root DIR] [--venv VENV]"
while [ $# -gt 0 ]; do
    case "$1" in
        --root|--source|--venv)
            [ -n "${2:-}" ] || { echo "install.sh: $1 needs a value; $usage" >&2; exit 2; }
            case "$1" in
                --root) root=$2 ;;
                --source) source=$2 ;;
                --venv) venv_from=$2 ;;
            esac
            shift 2 ;;
        *) echo "install.sh: unknown argument '$1'; $usage" >&2; exit 2 ;;
    esac
done

if [ -z "$root" ] && [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root (sudo), or use --root DIR to only lay out the files" >&2
    exit 1
fi

prefix="$root/opt/edge-app"
etc="$root/etc"
state="$root/var/lib/edge-app"
config="$etc/edge-app/config.yaml"
venv="$prefix/venv"

# The source decides the pip extra: ask before anything is installed.
if [ -z "$source" ] && [ ! -e "$config" ]; then
    if [ -t 0 ]; then
        printf 'frame source (oak:, openni2:, replay:FILE.mcap) [oak:]: '
        read -r source || true
        source=${source:-oak:}
    else
        echo "install.sh: no config yet and no --source; pass --source URI (oak:, openni2:," \
             "replay:FILE.mcap)" >&2
        exit 2
    fi
fi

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

install -d -m 0755 "$prefix" "$etc/edge-app" "$etc/systemd/system" "$etc/udev/rules.d" "$state"
install -m 0644 "$repo/README.md" "$prefix/README.md"
if [ -n "$venv_from" ]; then
    [ -x "$venv_from/bin/edge-app" ] || {
        echo "install.sh: --venv $venv_from has no bin/edge-app; install edge-app into it" >&2
        exit 1; }
    ln -sfn "$(cd "$venv_from" && pwd)" "$venv"
elif [ -z "$root" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet "$repo"
fi

if [ -z "$source" ]; then  # the config is there: its source, read as the service reads it
    if [ ! -x "$venv/bin/python" ]; then
        echo "install.sh: $config exists and there is no venv to read its source with; pass" \
             "--source URI or --venv VENV" >&2
        exit 2
    fi
    source=$("$venv/bin/python" -c \
        'import sys; from edge_app import config; print(config.load(sys.argv[1]).source.uri)' \
        "$config")
fi
case "$source" in
    oak:*) extra=oak ;;
    openni2:*) extra=openni2 ;;
    replay:*|dataset:*|*.mcap) extra="" ;;
    *) echo "install.sh: source '$source' is none of oak:, openni2:, replay:, dataset:" >&2
       exit 2 ;;
esac
if [ -n "$extra" ]; then
    echo "install.sh: source $source needs the pip extra [$extra]"
    if [ -z "$root" ]; then
        "$venv/bin/pip" install --quiet "$repo[$extra]"
    fi
fi

if [ ! -e "$config" ]; then
    uri=$(printf '%s' "$source" | sed 's/[&|\\]/\\&/g')
    sed -e "s|^\(  uri: \)\"replay:\".*|\1\"$uri\"  # set by install.sh --source|" \
        -e 's|^\(  console: \)true.*|\1false|' \
        "$repo/config/edge-app.example.yaml" > "$config"
    chmod 0640 "$config"
    [ -n "$root" ] || chgrp edge-app "$config"
    echo "install.sh: wrote $config (source $source); edit events and rules"
fi
if [ -x "$venv/bin/edge-app" ]; then  # relative paths of the config: from the service's folder
    (cd "$state" && "$venv/bin/edge-app" config check "$config")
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

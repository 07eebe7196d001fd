#!/usr/bin/env bash
# Install swarmd on a robot laptop (or, with --router, on the base station running `swarm router`).
#
#   sudo deploy/install.sh                          # from a source checkout, packages from PyPI
#   sudo deploy/install.sh --wheelhouse /media/usb/wheels   # offline: wheels copied beforehand
#   sudo deploy/install.sh --router                 # also install and enable swarm-router.service
#
# What it does (each step is idempotent; an existing config is never overwritten):
#   1. a system user "swarmd" (no login, home /var/lib/swarmd) in the dialout group (serial ports);
#   2. a virtualenv /opt/swarmd/venv with swarmd installed into it;
#   3. /etc/swarmd/robot.toml (from deploy/robot.example.toml) and /etc/swarmd/zenoh/*.json5,
#      /etc/swarmd/tls/ (empty, for `swarm certs`), the credentials example (never a real secret);
#   4. the udev rules (/dev/swarmd/roomba, urg, gas) and the systemd unit(s); enables swarmd.service.
#
# Options:
#   --source DIR       source checkout to install (default: the checkout holding this script)
#   --wheelhouse DIR   install offline from wheels in DIR (pip --no-index --find-links DIR)
#   --pip-args "ARGS"  extra arguments for pip install
#   --python PY        interpreter for the virtualenv (default: python3; needs >= 3.11)
#   --prefix DIR       install prefix (default: /opt/swarmd)
#   --root DIR         stage everything under DIR instead of / (packaging, tests); implies --no-system
#   --no-system        do not create the user, reload udev, or talk to systemd
#   --skip-venv        do not create the virtualenv (files only)
#   --router           also install swarm-router.service and enable it
#   --start            start (restart) the services now, not only at next boot
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source_dir="$(dirname "$here")"
wheelhouse=""
pip_args=""
python="python3"
prefix="/opt/swarmd"
root=""
system=1
venv=1
router=0
start=0
user="swarmd"

die() { echo "install.sh: error: $*" >&2; exit 2; }
say() { echo "install.sh: $*"; }

while [ $# -gt 0 ]; do
  case "$1" in
    --source) source_dir="${2:?--source needs a directory}"; shift 2 ;;
    --wheelhouse) wheelhouse="${2:?--wheelhouse needs a directory}"; shift 2 ;;
    --pip-args) pip_args="${2?--pip-args needs a value}"; shift 2 ;;
    --python) python="${2:?--python needs an interpreter}"; shift 2 ;;
    --prefix) prefix="${2:?--prefix needs a directory}"; shift 2 ;;
    --root) root="${2:?--root needs a directory}"; system=0; shift 2 ;;
    --no-system) system=0; shift ;;
    --skip-venv) venv=0; shift ;;
    --router) router=1; shift ;;
    --start) start=1; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown option '$1' (see --help)" ;;
  esac
done

case "$prefix" in /*) ;; *) die "--prefix='$prefix': must be an absolute path" ;; esac
[ -f "$source_dir/pyproject.toml" ] || die "--source='$source_dir': no pyproject.toml there"
[ -z "$wheelhouse" ] || [ -d "$wheelhouse" ] || die "--wheelhouse='$wheelhouse': not a directory"
if [ -n "$root" ]; then
  mkdir -p "$root" || die "--root='$root': cannot create"
  root="$(cd "$root" && pwd)"
fi
if [ "$system" = 1 ] && [ "$(id -u)" != 0 ]; then
  die "run as root (sudo), or use --root DIR / --no-system to stage files only"
fi

etc="$root/etc/swarmd"
deploy="$source_dir/deploy"

# 1. service user ---------------------------------------------------------------------------
if [ "$system" = 1 ]; then
  if ! id "$user" >/dev/null 2>&1; then
    useradd --system --user-group --home-dir /var/lib/swarmd --no-create-home \
      --shell /usr/sbin/nologin --comment "swarmd robot agent" "$user"
    say "created system user $user"
  fi
  getent group dialout >/dev/null || groupadd --system dialout
  usermod -a -G dialout "$user"
  say "user $user is in group dialout"
fi

# 2. virtualenv -----------------------------------------------------------------------------
if [ "$venv" = 1 ]; then
  "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "--python='$python': swarmd needs Python >= 3.11"
  mkdir -p "$root$prefix"
  [ -x "$root$prefix/venv/bin/python" ] || "$python" -m venv "$root$prefix/venv"
  # shellcheck disable=SC2086
  if [ -n "$wheelhouse" ]; then
    "$root$prefix/venv/bin/pip" install --no-index --find-links "$wheelhouse" $pip_args swarmd
  else
    "$root$prefix/venv/bin/pip" install --upgrade $pip_args "$source_dir"
  fi
  say "installed swarmd into $prefix/venv"
fi
install -d -m 0755 "$root$prefix/share/doc"
[ -f "$source_dir/docs/deploy.md" ] && install -m 0644 "$source_dir/docs/deploy.md" "$root$prefix/share/doc/deploy.md"

# 3. configuration --------------------------------------------------------------------------
install -d -m 0755 "$etc" "$etc/zenoh"
install -d -m 0750 "$etc/tls"
if [ -e "$etc/robot.toml" ]; then
  say "kept existing /etc/swarmd/robot.toml"
else
  install -m 0640 "$deploy/robot.example.toml" "$etc/robot.toml"
  say "wrote /etc/swarmd/robot.toml: set robot_id and the [zenoh] table"
fi
for f in "$deploy"/zenoh/*.json5; do
  name="$(basename "$f")"
  if [ -e "$etc/zenoh/$name" ] && ! cmp -s "$f" "$etc/zenoh/$name"; then
    install -m 0644 "$f" "$etc/zenoh/$name.dist"   # the user edited it: keep theirs, ship ours beside
    say "kept edited /etc/swarmd/zenoh/$name (new version: $name.dist)"
  else
    install -m 0644 "$f" "$etc/zenoh/$name"
  fi
done
install -m 0644 "$deploy/zenoh/credentials.example.txt" "$etc/zenoh/credentials.example.txt"
if [ "$system" = 1 ]; then
  chown -R root:"$user" "$etc"
  chmod 0640 "$etc/robot.toml"
fi

# 4. udev and systemd -----------------------------------------------------------------------
install -d -m 0755 "$root/etc/udev/rules.d" "$root/etc/systemd/system"
install -m 0644 "$deploy/udev/99-swarmd.rules" "$root/etc/udev/rules.d/99-swarmd.rules"
units=(swarmd.service)
[ "$router" = 1 ] && units+=(swarm-router.service)
for unit in "${units[@]}"; do
  sed "s#/opt/swarmd#$prefix#g" "$deploy/systemd/$unit" > "$root/etc/systemd/system/$unit"
  chmod 0644 "$root/etc/systemd/system/$unit"
done

if [ "$system" = 1 ]; then
  if command -v udevadm >/dev/null; then
    udevadm control --reload && udevadm trigger --subsystem-match=tty || true
  fi
  if [ -d /run/systemd/system ]; then
    systemctl daemon-reload
    systemctl enable "${units[@]}"
    [ "$start" = 1 ] && systemctl restart "${units[@]}"
    say "enabled ${units[*]}"
  else
    say "systemd is not running here: enable ${units[*]} by hand"
  fi
fi
say "done. Next: edit /etc/swarmd/robot.toml; $prefix/venv/bin/swarmd --config /etc/swarmd/robot.toml --check; systemctl start swarmd"

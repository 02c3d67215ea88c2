#!/usr/bin/env bash
# Install (or remove) ddsmc-swarm on a Debian/Ubuntu companion computer (arm64 or x86_64).
#
#   sudo deploy/install.sh [--source DIR | --wheel FILE] [--wheelhouse DIR] [--extras viz]
#                          [--config FILE]... [--tls DIR --node CN...] [--subnet CIDR]... [--enable UNIT]...
#                          [--chrony drone|ground]
#                          [--force]
#   sudo deploy/install.sh --rollback                  # back to the previously installed version
#   sudo deploy/install.sh --uninstall [--purge]
#   deploy/install.sh --root STAGING --no-venv        # lay files into an image/staging tree
#
# Lays down:
#   /opt/ddsmc/venvs/<stamp>            each install in its own venv (pip; skipped by --no-venv), VERSION inside
#   /opt/ddsmc/current, previous        links to the running and the previous venv; /opt/ddsmc/venv -> current
#   /opt/ddsmc/share/{docs,configs}     operations manual and example configs (always refreshed)
#   /etc/ddsmc, /etc/ddsmc/tls          per-drone configs and TLS material (0750 root:ddsmc; never overwritten
#                                       unless --force, so re-running keeps operator edits)
#   /var/lib/ddsmc                      flight logs (0750 ddsmc:ddsmc)
#   /etc/systemd/system/ddsmc-*.service the units
#   /usr/lib/sysusers.d/ddsmc.conf      the `ddsmc` system user (no login shell, in dialout for serial)
#   /usr/lib/tmpfiles.d/ddsmc.conf      directory ownership, re-applied at every boot
#
# --node is repeatable: a ground station runs two identities, `--node ground --node leader` (the dashboard
# joins as `ground`, the leader as `leader`). --subnet CIDR (repeatable) replaces the units' default
# IPAddressAllow (loopback + 10.42.0.0/24) with loopback + the given networks, in a drop-in.
#
# An upgrade (a new venv) is refused while any agent on this machine is airborne (its systemd Status line
# names a flight phase); --force overrides. --rollback points `current` back at `previous` and restarts
# nothing: restart the agent when the drone is on the ground.
#
# --chrony drone|ground: deploy/chrony/<role>.conf into /etc/chrony/conf.d/ddsmc.conf. Always: enables
# systemd-time-wait-sync.service, so time-sync.target (which the units wait for) means "clock synced".
#
# Idempotent: running it again upgrades the venv and units and changes nothing else.
# --root DIR: no systemctl, no user creation on the host. The user is declared through sysusers.d, so
# systemd-sysusers creates it at the image's first boot (or now, if DIR already holds /etc/passwd).
set -euo pipefail

PREFIX_OPT=/opt/ddsmc
ETC=/etc/ddsmc
STATE=/var/lib/ddsmc
UNIT_DIR=/etc/systemd/system
SYSUSERS=/usr/lib/sysusers.d/ddsmc.conf
TMPFILES=/usr/lib/tmpfiles.d/ddsmc.conf
UNITS=(ddsmc-agent@.service ddsmc-leader.service ddsmc-dashboard.service ddsmc-router.service)
USER_NAME=ddsmc

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"

root=/
source_dir=""
wheel=""
wheelhouse=""
extras=""
# The distribution's interpreter by default: a user-local one (pyenv, conda under /root or /home) is not
# readable by the ddsmc service user, and the venv links to it.
default_python=python3
[[ -x /usr/bin/python3 ]] && default_python=/usr/bin/python3
python_bin="${PYTHON:-$default_python}"
no_venv=0
uninstall=0
rollback=0
purge=0
force=0
tls_dir=""
nodes=()
subnets=()
chrony_role=""
configs=()
enables=()

usage() { awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "${BASH_SOURCE[0]}"; }
die() { echo "install.sh: $*" >&2; exit 2; }
log() { echo "ddsmc-install: $*"; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --root) root="${2:?--root needs a directory}"; shift 2 ;;
        --source) source_dir="${2:?}"; shift 2 ;;
        --wheel) wheel="${2:?}"; shift 2 ;;
        --wheelhouse) wheelhouse="${2:?}"; shift 2 ;;
        --extras) extras="${2:?}"; shift 2 ;;
        --python) python_bin="${2:?}"; shift 2 ;;
        --no-venv) no_venv=1; shift ;;
        --uninstall) uninstall=1; shift ;;
        --rollback) rollback=1; shift ;;
        --purge) purge=1; shift ;;
        --force) force=1; shift ;;
        --config) configs+=("${2:?}"); shift 2 ;;
        --tls) tls_dir="${2:?}"; shift 2 ;;
        --node) nodes+=("${2:?}"); shift 2 ;;
        --subnet) subnets+=("${2:?}"); shift 2 ;;
        --chrony) chrony_role="${2:?}"; shift 2 ;;
        --enable) enables+=("${2:?}"); shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown argument $1 (see --help)" ;;
    esac
done

root="$(realpath -m "$root")"
staging=0
[[ "$root" != "/" ]] && staging=1
R() { if [[ $staging -eq 1 ]]; then echo "$root$1"; else echo "$1"; fi; }

if [[ $staging -eq 0 && $(id -u) -ne 0 ]]; then
    die "installing onto this machine needs root (or use --root DIR for a staging tree)"
fi
if [[ -n "$tls_dir" && ${#nodes[@]} -eq 0 ]] || [[ -z "$tls_dir" && ${#nodes[@]} -gt 0 ]]; then
    die "--tls DIR and --node CN go together (e.g. --tls certs/ --node drone-1; a ground station: --node ground --node leader)"
fi
for n in ${nodes[@]+"${nodes[@]}"}; do
    [[ "$n" =~ ^(drone-[0-9]+|leader|ground)$ ]] || die "--node $n: expected drone-N, leader or ground"
done
[[ -z "$chrony_role" || "$chrony_role" =~ ^(drone|ground)$ ]] || die "--chrony $chrony_role: expected drone or ground"
for c in ${subnets[@]+"${subnets[@]}"}; do
    [[ "$c" =~ ^[0-9a-fA-F.:]+(/[0-9]{1,3})?$ ]] || die "--subnet $c: expected an address or CIDR (10.42.0.0/24)"
done

for u in ${enables[@]+"${enables[@]}"}; do
    template="$u"
    [[ "$u" == *@*.service ]] && template="${u%%@*}@.service"
    [[ -f "$here/systemd/$template" ]] || die "--enable $u: no unit $template"
    grep -q '^\[Install\]' "$here/systemd/$template" \
        || die "--enable $u: $template has no [Install] section on purpose (start it deliberately, never at boot)"
done

have() { command -v "$1" >/dev/null 2>&1; }
# DDSMC_SYSTEMCTL: the systemctl to ask about running agents (tests point it at a stand-in).
systemctl_cmd="${DDSMC_SYSTEMCTL:-systemctl}"
# systemctl only against the live host, and only when systemd is actually running it (not in a container
# or chroot image build, where systemctl would fail or act on the wrong system).
live_systemd() { [[ $staging -eq 0 ]] && have systemctl && [[ -d /run/systemd/system ]]; }

user_exists() {
    if [[ $staging -eq 1 ]]; then
        [[ -f "$root/etc/passwd" ]] && grep -q "^${USER_NAME}:" "$root/etc/passwd"
    else
        getent passwd "$USER_NAME" >/dev/null
    fi
}

# Numeric uid/gid of the ddsmc user *in the target system*: chown by name would consult the host's
# user database, which for a staging tree is the wrong one.
owner_ids() {
    if [[ $staging -eq 1 ]]; then
        own_uid="$(awk -F: -v u="$USER_NAME" '$1==u {print $3}' "$root/etc/passwd" 2>/dev/null || true)"
        own_gid="$(awk -F: -v u="$USER_NAME" '$1==u {print $3}' "$root/etc/group" 2>/dev/null || true)"
    else
        own_uid="$(id -u "$USER_NAME" 2>/dev/null || true)"
        own_gid="$(getent group "$USER_NAME" | cut -d: -f3 || true)"
    fi
    [[ -n "$own_uid" && -n "$own_gid" ]]
}

# Agents whose Status line (the agent's current phase, agent/app.py) says they are flying.
airborne_agents() {
    if ! live_systemd && [[ -z "${DDSMC_SYSTEMCTL:-}" ]]; then return 0; fi
    "$systemctl_cmd" show --type=service --property=Id,StatusText 'ddsmc-agent@*' 2>/dev/null \
        | awk -F= '$1=="Id" {id=$2} $1=="StatusText" && $2 ~ /^(ARMING|TAKEOFF|HOVER|FORMATION|FAILSAFE_HOLD|HOLD|LANDING)[:]/ {print id}'
}

# ------------------------------------------------------------------------------------------- rollback
if [[ $rollback -eq 1 ]]; then
    prev="$(R "$PREFIX_OPT/previous")"
    [[ -L "$prev" ]] || die "no previous version to roll back to ($PREFIX_OPT/previous is not there)"
    cur_target="$(readlink "$(R "$PREFIX_OPT/current")" || true)"
    prev_target="$(readlink "$prev")"
    ln -sfn "$prev_target" "$(R "$PREFIX_OPT/current.new")" && mv -T "$(R "$PREFIX_OPT/current.new")" "$(R "$PREFIX_OPT/current")"
    [[ -n "$cur_target" ]] && { ln -sfn "$cur_target" "$(R "$PREFIX_OPT/previous.new")" && mv -T "$(R "$PREFIX_OPT/previous.new")" "$prev"; }
    log "rolled back to $(cat "$(R "$PREFIX_OPT")/$prev_target/VERSION" 2>/dev/null || echo "$prev_target")" \
        "(restart the agents when on the ground: systemctl restart 'ddsmc-agent@*')"
    exit 0
fi

# ------------------------------------------------------------------------------------------- uninstall
if [[ $uninstall -eq 1 ]]; then
    if live_systemd; then
        # Stop every instance (ddsmc-agent@1, @2, ...) before the unit files go away.
        mapfile -t running < <(systemctl list-units --all --plain --no-legend 'ddsmc-*' | awk '{print $1}')
        for u in "${running[@]}"; do systemctl disable --now "$u" >/dev/null 2>&1 || true; done
        for u in "${UNITS[@]}"; do systemctl disable "$u" >/dev/null 2>&1 || true; done
    fi
    for u in "${UNITS[@]}"; do rm -f "$(R "$UNIT_DIR/$u")"; rm -rf "$(R "$UNIT_DIR/$u.d")"; done
    # Enabled instances leave symlinks in *.wants; a dangling one would make systemd warn at every boot.
    find "$(R "$UNIT_DIR")" -maxdepth 2 -type l -name 'ddsmc-*' -delete 2>/dev/null || true
    rm -rf "$(R "$PREFIX_OPT")"
    rm -f "$(R /usr/local/bin/ddsmc)" "$(R "$SYSUSERS")" "$(R "$TMPFILES")" "$(R /etc/chrony/conf.d/ddsmc.conf)"
    # systemd-time-wait-sync stays enabled on a live host (harmless, and other software may rely on it).
    [[ $staging -eq 1 ]] && rm -f "$(R "$UNIT_DIR/sysinit.target.wants/systemd-time-wait-sync.service")"
    if [[ $purge -eq 1 ]]; then
        rm -rf "$(R "$ETC")" "$(R "$STATE")"
        if [[ $staging -eq 0 ]] && user_exists; then userdel "$USER_NAME" || true; fi
        log "removed everything, including $ETC and $STATE"
    else
        log "removed programs and units; kept $ETC (configs, TLS keys) and $STATE (flight logs): --purge removes them"
    fi
    live_systemd && systemctl daemon-reload
    exit 0
fi

# ------------------------------------------------------------------------------------------- install
if [[ $no_venv -eq 0 ]]; then
    flying="$(airborne_agents)"
    if [[ -n "$flying" && $force -eq 0 ]]; then
        die "refusing to upgrade: airborne agents: $(echo $flying) (land first, or --force)"
    fi
fi
if [[ $staging -eq 1 && $no_venv -eq 0 ]]; then
    # A venv hard-codes its own absolute path in every script: one built at STAGING/opt/ddsmc/venv would
    # point into STAGING on the target. Build it inside the image (chroot) instead.
    die "--root without --no-venv would build a venv that points into $root; run install.sh inside the image's chroot, or pass --no-venv"
fi

install -d -m 0755 "$(R "$PREFIX_OPT")" "$(R "$PREFIX_OPT/share")" "$(R "$PREFIX_OPT/share/docs")" \
    "$(R "$PREFIX_OPT/share/configs")" "$(R "$UNIT_DIR")" "$(R /usr/lib/sysusers.d)" "$(R /usr/lib/tmpfiles.d)" \
    "$(R /usr/local/bin)"

# The system user: sysusers.d is idempotent and works for images (created at first boot) and hosts alike.
cat > "$(R "$SYSUSERS")" <<EOF
# ddsmc-swarm: the flight agent's account. No login shell; in dialout for the autopilot serial port.
u $USER_NAME - "ddsmc-swarm flight agent" $STATE /usr/sbin/nologin
m $USER_NAME dialout
EOF
chmod 0644 "$(R "$SYSUSERS")"
cat > "$(R "$TMPFILES")" <<EOF
# ddsmc-swarm: configs readable by the agent only, flight logs owned by it.
d $ETC 0750 root $USER_NAME -
d $ETC/tls 0750 root $USER_NAME -
d $STATE 0750 $USER_NAME $USER_NAME -
EOF
chmod 0644 "$(R "$TMPFILES")"

if [[ $staging -eq 0 ]]; then
    if have systemd-sysusers; then
        systemd-sysusers "$SYSUSERS"
    elif ! user_exists; then
        useradd --system --user-group --home-dir "$STATE" --no-create-home --shell /usr/sbin/nologin \
            --comment "ddsmc-swarm flight agent" "$USER_NAME"
    fi
    # Also for a user that predates this install (sysusers 'm' lines do this too; usermod is harmless).
    getent group dialout >/dev/null && usermod -a -G dialout "$USER_NAME"
elif [[ -f "$root/etc/passwd" ]] && have systemd-sysusers; then
    systemd-sysusers --root="$root" "$(R "$SYSUSERS")"
else
    log "staging root: user $USER_NAME declared in $SYSUSERS; systemd-sysusers creates it at first boot"
fi

install -d -m 0750 "$(R "$ETC")" "$(R "$ETC/tls")" "$(R "$STATE")"
own_uid="" own_gid=""
if owner_ids; then
    { chown "0:$own_gid" "$(R "$ETC")" "$(R "$ETC/tls")" && chown "$own_uid:$own_gid" "$(R "$STATE")"; } \
        || log "could not set owners (not root?): tmpfiles.d sets them at the next boot"
fi

for u in "${UNITS[@]}"; do
    install -m 0644 "$here/systemd/$u" "$(R "$UNIT_DIR/$u")"
    dropin="$(R "$UNIT_DIR/$u.d")/10-subnets.conf"
    if [[ ${#subnets[@]} -gt 0 ]]; then
        install -d -m 0755 "$(dirname "$dropin")"
        # An empty assignment resets the unit's list before the new one.
        printf '# Written by install.sh --subnet: loopback and the swarm networks only.\n[Service]\nIPAddressAllow=\nIPAddressAllow=localhost %s\n' \
            "${subnets[*]}" > "$dropin"
        chmod 0644 "$dropin"
    fi
done

# Shipped examples and docs are ours: always refreshed. Configs in /etc/ddsmc are the operator's.
if [[ -d "$repo/configs/field" ]]; then
    rm -rf "$(R "$PREFIX_OPT/share/configs/field")"
    cp -r "$repo/configs/field" "$(R "$PREFIX_OPT/share/configs/field")"
    chmod -R u=rwX,go=rX "$(R "$PREFIX_OPT/share/configs/field")"
fi
[[ -f "$repo/docs/operations.md" ]] && install -m 0644 "$repo/docs/operations.md" "$(R "$PREFIX_OPT/share/docs/operations.md")"

install_private() {  # SRC DEST MODE: copy unless DEST exists (then only with --force)
    local src="$1" dest="$2" mode="$3"
    [[ -f "$src" ]] || die "$src: no such file"
    if [[ -e "$dest" && $force -eq 0 ]]; then
        if cmp -s "$src" "$dest"; then return 0; fi
        log "kept existing $dest (differs from $src; --force to replace)"
        return 0
    fi
    install -m "$mode" "$src" "$dest"
    if [[ -n "$own_gid" ]]; then chown "0:$own_gid" "$dest"; fi
}

for c in ${configs[@]+"${configs[@]}"}; do
    install_private "$c" "$(R "$ETC/$(basename "$c")")" 0640
done
if [[ -n "$tls_dir" ]]; then
    # Only what this node needs: the CA certificate (not its key!) and this node's own pair.
    install_private "$tls_dir/ca.pem" "$(R "$ETC/tls/ca.pem")" 0644
    for node_cn in "${nodes[@]}"; do
        install_private "$tls_dir/$node_cn.pem" "$(R "$ETC/tls/$node_cn.pem")" 0644
        install_private "$tls_dir/$node_cn-key.pem" "$(R "$ETC/tls/$node_cn-key.pem")" 0640
    done
    [[ -f "$tls_dir/ca-key.pem" ]] && log "note: $tls_dir/ca-key.pem was NOT copied: the CA key stays on the ground station"
fi

if [[ $no_venv -eq 0 ]]; then
    # A new venv per install: the running agent keeps its files until restarted, and --rollback is one link.
    stamp="$(date -u +%Y%m%dT%H%M%SZ)-$$"
    venv="$PREFIX_OPT/venvs/$stamp"
    install -d -m 0755 "$PREFIX_OPT/venvs"
    "$python_bin" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
        || die "$python_bin is older than 3.11 (see docs/operations.md: Python on JetPack)"
    "$python_bin" -m venv "$venv"
    target="${wheel:-${source_dir:-$repo}}"
    [[ -e "$target" ]] || die "$target: no such source directory or wheel"
    [[ -n "$extras" ]] && target="$target[$extras]"
    pip_args=(--disable-pip-version-check --no-input)
    # Field machines often have no internet: a wheelhouse made on the ground (pip download) suffices.
    [[ -n "$wheelhouse" ]] && pip_args+=(--no-index --find-links "$wheelhouse")
    "$venv/bin/pip" install "${pip_args[@]}" --upgrade "$target" || { rm -rf "$venv"; die "pip install failed"; }
    # Smoke test as the service user: a broken install, or an interpreter the user cannot reach, fails
    # here rather than at the drone's next boot.
    if have runuser && user_exists; then
        runuser -u "$USER_NAME" -- "$venv/bin/ddsmc" --help >/dev/null \
            || die "$USER_NAME cannot run $venv/bin/ddsmc (base interpreter $(readlink -f "$venv/bin/python")" \
                   "not readable by it? use --python /usr/bin/python3.11 and --uninstall first)"
    else
        "$venv/bin/ddsmc" --help >/dev/null
    fi
    "$venv/bin/ddsmc" --version | awk '{print $2}' > "$venv/VERSION"
    # Switch: previous <- current, current <- the new venv (rename over the link: atomic).
    if [[ -L "$PREFIX_OPT/current" ]]; then
        ln -sfn "$(readlink "$PREFIX_OPT/current")" "$PREFIX_OPT/previous.new" && mv -T "$PREFIX_OPT/previous.new" "$PREFIX_OPT/previous"
    fi
    ln -sfn "venvs/$stamp" "$PREFIX_OPT/current.new" && mv -T "$PREFIX_OPT/current.new" "$PREFIX_OPT/current"
    # The units run /opt/ddsmc/venv/bin/ddsmc: a link to current (an old single venv directory is replaced).
    [[ -d "$PREFIX_OPT/venv" && ! -L "$PREFIX_OPT/venv" ]] && rm -rf "$PREFIX_OPT/venv"
    ln -sfn current "$PREFIX_OPT/venv.new" && mv -T "$PREFIX_OPT/venv.new" "$PREFIX_OPT/venv"
    ln -sfn "$PREFIX_OPT/venv/bin/ddsmc" /usr/local/bin/ddsmc
    # Keep the running one, the previous one and one more; older venvs go.
    keep="$(readlink "$PREFIX_OPT/current") $(readlink "$PREFIX_OPT/previous" 2>/dev/null || true)"
    ls -1d "$PREFIX_OPT"/venvs/*/ 2>/dev/null | sort | head -n -3 | while read -r old; do
        [[ " $keep " == *" venvs/$(basename "$old") "* ]] || rm -rf "$old"
    done
    log "installed ddsmc $(cat "$venv/VERSION") into $venv (current; previous: $(readlink "$PREFIX_OPT/previous" 2>/dev/null || echo none))"
fi

if [[ -n "$chrony_role" ]]; then
    install -d -m 0755 "$(R /etc/chrony/conf.d)"
    install -m 0644 "$here/chrony/$chrony_role.conf" "$(R /etc/chrony/conf.d/ddsmc.conf)"
    log "chrony: $chrony_role configuration in /etc/chrony/conf.d/ddsmc.conf (needs the chrony package)"
fi

if live_systemd; then
    systemd-tmpfiles --create "$TMPFILES" || true
    systemctl daemon-reload
    # time-sync.target means nothing unless something waits for the clock to be synchronised.
    systemctl enable systemd-time-wait-sync.service || log "could not enable systemd-time-wait-sync.service"
    [[ -n "$chrony_role" ]] && { systemctl restart chrony.service 2>/dev/null || log "chrony not running (apt-get install chrony)"; }
    for u in ${enables[@]+"${enables[@]}"}; do systemctl enable "$u"; done
else
    # Without a running systemd (staging tree, container) enable by hand: the same symlinks systemctl makes.
    install -d -m 0755 "$(R "$UNIT_DIR/sysinit.target.wants")"
    ln -sfn /lib/systemd/system/systemd-time-wait-sync.service \
        "$(R "$UNIT_DIR/sysinit.target.wants/systemd-time-wait-sync.service")"
fi
if ! live_systemd && [[ ${#enables[@]} -gt 0 ]]; then
    install -d -m 0755 "$(R "$UNIT_DIR/multi-user.target.wants")"
    for u in "${enables[@]}"; do
        template="$u"
        [[ "$u" == *@*.service ]] && template="${u%%@*}@.service"
        [[ -f "$(R "$UNIT_DIR/$template")" ]] || die "--enable $u: no unit $template"
        ln -sfn "$UNIT_DIR/$template" "$(R "$UNIT_DIR/multi-user.target.wants/$u")"
    done
fi

log "done (root $root). Next: put /etc/ddsmc/drone-<id>.yaml and TLS files in place, then" \
    "'ddsmc config check /etc/ddsmc/drone-<id>.yaml' and 'systemctl enable --now ddsmc-agent@<id>'"

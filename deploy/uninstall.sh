#!/usr/bin/env bash
# Remove ddsmc-swarm: programs and units; configs and flight logs stay unless --purge.
#   sudo deploy/uninstall.sh [--purge] [--root DIR]
exec "$(dirname "${BASH_SOURCE[0]}")/install.sh" --uninstall "$@"

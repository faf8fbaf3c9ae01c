#!/bin/sh
# Base images for docker/compose.yaml built from Debian's packages, for machines that
# reach a Debian mirror and PyPI but no container registry:
#   sudo sh docker/offline/build-base-images.sh
#   TOPOMERGE_ADMIN_TOKENS=... docker compose -f docker/compose.yaml \
#       -f docker/offline/compose.override.yaml up --build
# It makes topomerge-offline/python:3.11 (Debian 12's Python 3.11 standing in for
# python:3.11-slim) and topomerge-offline/postgres:15 (Debian 12's PostgreSQL 15 and
# postgres-entrypoint.sh standing in for postgres:16). Needs debootstrap and root.
# The certificate authorities this machine added (/usr/local/share/ca-certificates, or
# the .crt files in EXTRA_CA_CERTS) are trusted in the Python image too, so that pip
# in the build reaches PyPI through the same TLS-inspecting proxy the host does.
set -eu
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
HERE=$(cd "$(dirname "$0")" && pwd)
CA_DIR=${EXTRA_CA_CERTS:-/usr/local/share/ca-certificates}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

rootfs() {  # rootfs DIR PACKAGES: a minimal Debian 12 with PACKAGES, apt caches emptied
    debootstrap --variant=minbase --include="$2" bookworm "$1" "$MIRROR" > "$WORK/log" \
        || { tail -20 "$WORK/log"; exit 1; }
    rm -rf "$1"/var/cache/apt/archives/*.deb "$1"/var/lib/apt/lists/*
}

rootfs "$WORK/python" python3,python3-pip,python3-venv,ca-certificates
# like python:3.11-slim: `python` and `pip` on PATH, pip allowed to install system-wide
rm -f "$WORK"/python/usr/lib/python3.*/EXTERNALLY-MANAGED
ln -sf python3 "$WORK/python/usr/bin/python"
ln -sf pip3 "$WORK/python/usr/bin/pip"
if ls "$CA_DIR"/*.crt > /dev/null 2>&1; then
    cp "$CA_DIR"/*.crt "$WORK/python/usr/local/share/ca-certificates/"
    chroot "$WORK/python" update-ca-certificates > /dev/null
fi
tar -C "$WORK/python" -c . | docker import \
    -c 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8' \
    -c 'CMD ["python3"]' - topomerge-offline/python:3.11

rootfs "$WORK/postgres" postgresql-15
install -m 0755 "$HERE/postgres-entrypoint.sh" "$WORK/postgres/usr/local/bin/postgres-entrypoint.sh"
tar -C "$WORK/postgres" -c . | docker import \
    -c 'ENV PATH=/usr/lib/postgresql/15/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 PGDATA=/var/lib/postgresql/data' \
    -c 'EXPOSE 5432' \
    -c 'ENTRYPOINT ["/usr/local/bin/postgres-entrypoint.sh"]' - topomerge-offline/postgres:15
docker image ls 'topomerge-offline/*'

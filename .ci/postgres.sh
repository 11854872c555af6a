#!/usr/bin/env bash
# A throw-away PostgreSQL server for the Optuna multi-worker tests, on 127.0.0.1 only, trust auth.
#
# Installs Debian's `postgresql` when no server binaries are found, starts a cluster (initdb and
# postgres refuse to run as root, so as the `postgres` user), creates the test database, and prints
# the SQLAlchemy URL on stdout (all logs go to stderr). Idempotent: a running server is reused.
#
#   SB3_PEMADDPG_TEST_POSTGRES_URL="$(.ci/postgres.sh)"; export SB3_PEMADDPG_TEST_POSTGRES_URL
#
# Settings (environment): SB3_PEMADDPG_PG_PORT (55432), SB3_PEMADDPG_PG_DATA (/tmp/sb3_pemaddpg_pg/data),
# SB3_PEMADDPG_PG_DB (sb3_pemaddpg_test).
set -euo pipefail

port="${SB3_PEMADDPG_PG_PORT:-55432}"
data="${SB3_PEMADDPG_PG_DATA:-/tmp/sb3_pemaddpg_pg/data}"
db="${SB3_PEMADDPG_PG_DB:-sb3_pemaddpg_test}"
log() { echo "postgres.sh: $*" >&2; }

find_bindir() {
    # Debian keeps the server binaries out of PATH, under /usr/lib/postgresql/<major>/bin.
    local dir
    for dir in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
        if [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ]; then echo "$dir"; return 0; fi
    done
    if command -v initdb >/dev/null && command -v pg_ctl >/dev/null; then dirname "$(command -v initdb)"; return 0; fi
    return 1
}

if ! bindir="$(find_bindir)"; then
    sudo=""
    if [ "$(id -u)" != 0 ]; then
        # Without root, only a sudo that needs no password can install it (CI must not hang on a prompt).
        if command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
            sudo="sudo -n"
        else
            log "no PostgreSQL server found, and neither root nor password-less sudo to install it: none started"
            exit 1
        fi
    fi
    if ! command -v apt-get >/dev/null; then
        log "no PostgreSQL server found and no apt-get to install Debian's postgresql: none started"
        exit 1
    fi
    log "no PostgreSQL server found; installing Debian's postgresql"
    $sudo apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq postgresql >&2
    bindir="$(find_bindir)" || { log "postgresql installed but initdb/pg_ctl not found"; exit 1; }
fi

# As root, run the server tools as `postgres`; as anyone else, as oneself.
as_owner() {
    if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
owner="$(id -un)"
if [ "$(id -u)" = 0 ]; then
    owner=postgres
    id postgres >/dev/null 2>&1 || { log "running as root needs a 'postgres' user to own the server: none started"; exit 1; }
fi

ready() { "$bindir/pg_isready" -q -h 127.0.0.1 -p "$port" 2>/dev/null || pg_isready -q -h 127.0.0.1 -p "$port"; }

if ready; then
    log "a server already answers on 127.0.0.1:$port; reusing it"
else
    mkdir -p "$(dirname "$data")"
    if [ "$(id -u)" = 0 ]; then chown "$owner" "$(dirname "$data")"; fi
    if [ ! -s "$data/PG_VERSION" ]; then
        log "initdb $data"
        as_owner "$bindir/initdb" -D "$data" -U postgres --auth=trust --encoding=UTF8 >&2
    fi
    log "starting the server on 127.0.0.1:$port"
    # Sockets in the data folder: /var/run/postgresql may be missing or not writable.
    as_owner "$bindir/pg_ctl" -D "$data" -l "$data/server.log" -w -t 60 \
        -o "-h 127.0.0.1 -p $port -k $data -c max_connections=200" start >&2
    ready || { log "the server did not come up; see $data/server.log"; exit 1; }
fi

psql_() { psql -h 127.0.0.1 -p "$port" -U postgres -v ON_ERROR_STOP=1 -qtA "$@"; }
if [ "$(psql_ -d postgres -c "SELECT 1 FROM pg_database WHERE datname = '$db'")" != 1 ]; then
    log "creating database $db"
    psql_ -d postgres -c "CREATE DATABASE $db" >&2
fi

echo "postgresql+psycopg2://postgres@127.0.0.1:$port/$db"

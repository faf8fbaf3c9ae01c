# The topomerge service on PostgreSQL.
#   export TOPOMERGE_ADMIN_TOKENS=$(python3 -c "import secrets; print(secrets.token_urlsafe(24))")
#   docker compose -f docker/compose.yaml up --build
# Two API replicas on http://127.0.0.1:8000 and :8001 (docs at /docs, viewer at /) and
# two merge workers (`topomerge worker`); put a load balancer in front of the APIs.
# Without registry access, docker/offline/ builds the base images from Debian's packages:
#   docker compose -f docker/compose.yaml -f docker/offline/compose.override.yaml up --build
# (run so on the development machine, README.md "Docker"; tests/cli/test_compose_file.py
# checks its commands, settings and packages against the code.)
name: topomerge

services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: topomerge
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-topomerge}
      POSTGRES_DB: topomerge
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U topomerge -d topomerge"]
      interval: 5s
      timeout: 3s
      retries: 20

  # Two API replicas (no merging in them) and two merge workers, all on one PostgreSQL.
  api1: &api
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: topomerge:latest
    command: ["topomerge", "serve", "--no-worker"]
    depends_on:
      db:
        condition: service_healthy
    environment: &env
      TOPOMERGE_DATABASE_URL: postgresql+psycopg://topomerge:${POSTGRES_PASSWORD:-topomerge}@db:5432/topomerge
      # without a token the service would bind 127.0.0.1 inside the container: unreachable
      TOPOMERGE_ADMIN_TOKENS: ${TOPOMERGE_ADMIN_TOKENS:?set TOPOMERGE_ADMIN_TOKENS (at least 16 characters)}
      TOPOMERGE_ROBOT_TOKENS: ${TOPOMERGE_ROBOT_TOKENS:-}
      TOPOMERGE_READ_TOKENS: ${TOPOMERGE_READ_TOKENS:-}
    ports:
      - "127.0.0.1:8000:8000"
    restart: unless-stopped

  api2:
    <<: *api
    ports:
      - "127.0.0.1:8001:8000"

  worker1: &worker
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: topomerge:latest
    command: ["topomerge", "worker"]
    depends_on:
      db:
        condition: service_healthy
      api1:
        condition: service_started
    environment: *env
    healthcheck:
      disable: true  # no HTTP port; a dead worker's spaces are claimed again after its lease
    restart: unless-stopped

  worker2:
    <<: *worker

volumes:
  pgdata:

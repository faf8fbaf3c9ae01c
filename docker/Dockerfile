# The topomerge service: `topomerge serve` on port 8000, as a non-root user.
# Build from the repository root:  docker build -f docker/Dockerfile -t topomerge .
# (Built on the development machine from docker/offline's base image; see README.md.)

# The base image; docker/offline/ builds a stand-in from Debian's packages for machines
# without registry access.
ARG PYTHON_IMAGE=python:3.11-slim

FROM ${PYTHON_IMAGE} AS build
WORKDIR /src
COPY pyproject.toml README.md LICENSE ./
COPY schemas schemas
COPY merging merging
COPY robots robots
COPY service service
COPY topomerge topomerge
# wheels of topomerge and all its dependencies, so the final stage needs no compiler
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM ${PYTHON_IMAGE}
RUN useradd --system --uid 10001 --user-group --home-dir /data --create-home topomerge
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir --no-index /wheels/*.whl && rm -rf /wheels
USER topomerge
WORKDIR /data
# Without tokens `topomerge serve` binds 127.0.0.1 only (an open API stays off the network),
# so give TOPOMERGE_ADMIN_TOKENS (and robot/read tokens) to reach it from outside.
ENV PYTHONUNBUFFERED=1 \
    TOPOMERGE_HOST=0.0.0.0 \
    TOPOMERGE_PORT=8000 \
    TOPOMERGE_DB_PATH=/data/topomerge.db \
    TOPOMERGE_LOG_FORMAT=json
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; url = 'http://127.0.0.1:' + os.environ.get('TOPOMERGE_PORT', '8000') + '/readyz'; sys.exit(0 if urllib.request.urlopen(url, timeout=2).status == 200 else 1)"]
CMD ["topomerge", "serve"]

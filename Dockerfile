# kneetune image: the clinician dashboard (default command) and the headless demo.
#   docker build -t kneetune .
#   docker run --rm -p 127.0.0.1:8000:8000 -v kneetune-data:/data kneetune      # dashboard
#   docker run --rm -v kneetune-data:/data kneetune python -m app demo           # demo
# Inside the container the server binds 0.0.0.0 (the container's own interface); publish
# it on the host's loopback only, as above. First admin:
#   docker run --rm -it -v kneetune-data:/data kneetune python -m server create-admin
# The image runs as uid 10001. A named volume takes /data's owner from the image; a host
# directory mounted at /data must be writable by that uid: `chown 10001:10001 DIR`.
# Without a registry, `make docker-check` builds it on a local Debian base (debootstrap) with
# buildah and runs it with podman; any Debian bookworm base with python3 and python3-venv works.
FROM python:3.11-slim-bookworm

# pip's index settings for the build only (not kept in the image), e.g. a mirror:
#   --build-arg PIP_INDEX_URL=https://mirror.example/simple
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_FIND_LINKS
ARG PIP_TRUSTED_HOST
ARG PIP_CERT

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MUJOCO_GL=disable \
    KNEETUNE_DATA_DIR=/data \
    KNEETUNE_HOST=0.0.0.0 \
    KNEETUNE_PORT=8000 \
    PYTHONPATH=/opt/kneetune \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

WORKDIR /opt/kneetune

# Dependencies first, so code changes do not reinstall them: the runtime dependencies of
# pyproject.toml only (no test tools), at the versions pinned in requirements.lock, into a
# virtual environment (Debian's python3 refuses system-wide pip installs). Then, to slim the
# image: pip and setuptools go (nothing is installed at run time), the packages' own test
# suites go, and so does the Rerun viewer binary (rerun_cli, ~290 MB): the server only writes
# .rrd recordings, which are opened in the viewer on the clinician's machine.
COPY requirements.lock pyproject.toml ./
RUN python3 -m venv "$VIRTUAL_ENV" \
    && python3 -c "import tomllib; print(*tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies'], sep='\n')" > /tmp/runtime.txt \
    && pip install --no-cache-dir -r /tmp/runtime.txt -c requirements.lock \
    && pip uninstall --yes pip setuptools \
    && site="$(python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
    && rm -r /tmp/runtime.txt "$site/rerun_cli" "$VIRTUAL_ENV/bin/rerun" \
    && find "$site" -type d -name tests -prune -exec rm -r {} +

COPY README.md Makefile ./
COPY app ./app
COPY server ./server
COPY plant ./plant
COPY sim ./sim
COPY tuner ./tuner
COPY migrations ./migrations
COPY static ./static
COPY docs ./docs
# The code runs from /opt/kneetune (PYTHONPATH); no build step, so no build backend needed.
RUN python -c "import server.cli, plant, sim.plant, tuner" \
    && groupadd --gid 10001 kneetune \
    && useradd --create-home --uid 10001 --gid 10001 kneetune \
    && mkdir -p /data \
    && chown 10001:10001 /data

USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000
# Probes the port the server listens on (KNEETUNE_PORT), on the container's loopback.
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/health' % os.environ.get('KNEETUNE_PORT', '8000'), timeout=4)"]
CMD ["python", "-m", "server", "serve"]

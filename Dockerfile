# kneetune image: the clinician dashboard (default command) and the headless demo.
#   docker build -t kneetune .
#   docker run --rm -p 127.0.0.1:8000:8000 -v kneetune-data:/data kneetune      # dashboard
#   docker run --rm -v kneetune-data:/data kneetune python -m app demo           # demo
# Inside the container the server binds 0.0.0.0 (the container's own interface); publish
# it on the host's loopback only, as above. First admin:
#   docker run --rm -it -v kneetune-data:/data kneetune python -m server create-admin
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MUJOCO_GL=disable \
    KNEETUNE_DATA_DIR=/data \
    KNEETUNE_HOST=0.0.0.0 \
    KNEETUNE_PORT=8000 \
    PYTHONPATH=/opt/kneetune

WORKDIR /opt/kneetune

# Dependencies first (pinned), so code changes do not reinstall them.
COPY requirements.lock ./
RUN pip install -r requirements.lock

COPY pyproject.toml README.md Makefile ./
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
    && useradd --create-home --uid 10001 kneetune \
    && mkdir -p /data \
    && chown kneetune:kneetune /data

USER kneetune
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/', timeout=4)"]
CMD ["python", "-m", "server", "serve"]

# One image for every mada service; the command picks the process.
#   docker build --build-arg BASE_IMAGE=python:3.11-slim-bookworm .   # another Python 3.11 base
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLCONFIGDIR=/tmp/matplotlib MPLBACKEND=Agg
WORKDIR /app
# 1. the dependencies alone (pyproject's list, pinned by constraints.txt): this layer is rebuilt
#    only when one of these two files changes, not on every source edit
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
      > /tmp/requirements.txt \
 && pip install -c constraints.txt -r /tmp/requirements.txt "setuptools>=70.1" wheel \
 && rm /tmp/requirements.txt
# 2. the sources, installed without touching the dependencies
COPY README.md ./
COPY common ./common
COPY services ./services
COPY config ./config
RUN pip install --no-deps --no-build-isolation . \
 && useradd --create-home --uid 1000 mada \
 && mkdir -p /recordings /out /state
# Starts as root only to take the host user's uid from the mounted secret and to make the
# bind-mounted folders writable, then runs the command as that user (services/runtime/container.py).
ENTRYPOINT ["python", "-m", "services.runtime.container"]
CMD ["mada", "--help"]

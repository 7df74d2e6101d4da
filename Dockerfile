# One image for every mada service; the command picks the process.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml constraints.txt README.md ./
COPY common ./common
COPY services ./services
COPY config ./config
RUN pip install -c constraints.txt .
RUN useradd --create-home mada && mkdir -p /recordings /out && chown mada /recordings /out
USER mada
VOLUME ["/recordings", "/out"]
CMD ["mada", "--help"]

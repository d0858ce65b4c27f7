# panoloc on Debian 12. Build from the repository root:
#   docker build -f docker/Dockerfile -t panoloc .
#   docker run --rm panoloc                      # segments of the bundled Intel log excerpt
#   docker run --rm -v /path/to/data:/data -e PANOLOC_DATA_DIR=/data panoloc
# The image reuses the project's own install and build scripts, so it installs exactly what a
# fresh machine gets from scripts/install-deps.sh.
FROM debian:12

WORKDIR /opt/panoloc
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN bash scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*

COPY . .
RUN PANOLOC_BUILD_DIR=/opt/panoloc/build bash scripts/build.sh

ENV PANOLOC_BUILD_DIR=/opt/panoloc/build
ENTRYPOINT ["bash", "scripts/run.sh"]

# panoloc-server on Debian 12, built with the project's own scripts/install-deps.sh and
# scripts/build.sh (exactly what the README runs on a fresh machine). From the repository root:
#   docker build -f docker/Dockerfile -t panoloc .
#   docker compose -f docker/compose.yaml up -d          # server, database on a named volume
# The server runs as the unprivileged user `panoloc`; its database lives in /var/lib/panoloc (a
# volume). See docker/README.md for TLS, tokens and the main job (scripts/run.sh).
FROM debian:12

WORKDIR /opt/panoloc
# The install script alone first, so that the package layer is cached across source changes.
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN bash scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*

COPY . .
ENV PANOLOC_BUILD_DIR=/opt/panoloc/build
RUN bash scripts/build.sh \
 && install -m 0755 build/server/panoloc-server build/server/panoloc-sim \
      build/server/panoloc-extract build/client/panoloc /usr/local/bin/

# The build stays owned by root; the server's user owns its database directory and nothing else.
RUN groupadd --system --gid 10001 panoloc \
 && useradd --system --uid 10001 --gid panoloc --no-create-home \
      --home-dir /var/lib/panoloc --shell /usr/sbin/nologin panoloc \
 && install -d -o panoloc -g panoloc -m 0750 /var/lib/panoloc
VOLUME ["/var/lib/panoloc"]
USER panoloc:panoloc
WORKDIR /var/lib/panoloc

EXPOSE 50051
# `panoloc status` exits 0 when the server is serving. With --token_file or TLS, the health check
# needs the same credentials (docker/README.md).
HEALTHCHECK --interval=10s --timeout=5s --start-period=15s --retries=3 \
  CMD ["panoloc", "status", "--server", "127.0.0.1:50051", "--timeout", "3"]

# SIGTERM (docker stop) drains the streams and closes the database cleanly. As PID 1 the server
# still gets it: it blocks SIGTERM and SIGINT and waits for them with sigwait, so no init is needed.
STOPSIGNAL SIGTERM
ENTRYPOINT ["panoloc-server"]
# Plaintext on every interface of the container: the server refuses a non-loopback address
# without TLS unless --allow_insecure_remote is given. Publish the port on the host's loopback
# only (compose.yaml does), or use --tls_cert/--tls_key for remote clients.
CMD ["--listen=0.0.0.0:50051", "--allow_insecure_remote", "--db=/var/lib/panoloc/panoloc.db", \
     "--scanner=none"]

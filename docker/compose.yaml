# panoloc-server with its map database on a named volume. From the repository root:
#   docker compose -f docker/compose.yaml up -d --build
#   docker compose -f docker/compose.yaml exec panoloc panoloc status
#   ./build/client/panoloc map ls --server 127.0.0.1:50051        # from the host
# PANOLOC_SCANNER, PANOLOC_MODE and PANOLOC_MAP (environment, or an .env file next to this file)
# choose the scanner and the engine; the defaults map the simulated laboratory into map "lab".
# Set PANOLOC_MAP= (empty) for chained or best-match, which take no map.
name: panoloc

services:
  panoloc:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: panoloc:latest
    restart: unless-stopped
    command:
      # Inside the container the server must listen on 0.0.0.0 for the published port to reach
      # it. Without TLS it refuses any non-loopback address unless told explicitly, hence
      # --allow_insecure_remote; the port below is therefore published on the host's loopback
      # only. For remote clients, mount a certificate and key instead and replace that flag by
      # --tls_cert=/run/secrets/... --tls_key=/run/secrets/... (docker/README.md).
      - --listen=0.0.0.0:50051
      - --allow_insecure_remote
      - --db=/var/lib/panoloc/panoloc.db
      - --scanner=${PANOLOC_SCANNER:-sim:lab_c_drive}
      - --mode=${PANOLOC_MODE:-mapping}
      - --map=${PANOLOC_MAP-lab}
    ports:
      - "127.0.0.1:50051:50051"
    volumes:
      - panoloc-data:/var/lib/panoloc
    # docker stop sends SIGTERM: streams drain, the database is closed, exit status 0.
    stop_signal: SIGTERM
    stop_grace_period: 10s
    healthcheck:
      test: ["CMD", "panoloc", "status", "--server", "127.0.0.1:50051", "--timeout", "3"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 15s

volumes:
  # Created on first start with the ownership of the image's /var/lib/panoloc (user panoloc).
  panoloc-data:

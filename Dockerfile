# syntax=docker/dockerfile:1
# aranet service image: dependencies compiled in their own layer (cargo-chef), so editing our
# sources rebuilds only our crates; small non-root runtime carrying the binary and models/.
#   docker build -t aranet .
#   docker run --rm -p 8080:8080 -p 8081:8081 -p 50051:50051 aranet
# Without a registry or a compiler in the image: deploy/container-check.sh (a Debian base made
# by debootstrap, the host's binary, `--target prebuilt`; docs/operations.md "Container").

ARG RUST_VERSION=1.95
ARG DEBIAN_RELEASE=bookworm
# The runtime's base image (deploy/container-check.sh passes one it imported locally).
ARG RUNTIME_BASE=debian:${DEBIAN_RELEASE}-slim

FROM rust:${RUST_VERSION}-slim-${DEBIAN_RELEASE} AS chef
RUN cargo install cargo-chef --locked --version 0.1.78
WORKDIR /src

# Recipe = manifests, lockfile and target layout only: it changes when dependencies do.
FROM chef AS planner
COPY . .
RUN cargo chef prepare --recipe-path recipe.json --bin aranet

FROM chef AS builder
COPY --from=planner /src/recipe.json recipe.json
RUN cargo chef cook --release --locked --recipe-path recipe.json --bin aranet
COPY . .
RUN cargo build --release --locked --bin aranet \
    && install -D -m 0755 target/release/aranet /out/aranet

# Everything of the runtime image but the binary.
FROM ${RUNTIME_BASE} AS runtime-base
RUN groupadd --system --gid 10001 aranet \
    && useradd --system --uid 10001 --gid aranet --home-dir /opt/aranet --shell /usr/sbin/nologin aranet
COPY deploy/docker/healthcheck /usr/local/bin/aranet-healthcheck
COPY --chown=root:root models/ /opt/aranet/models/
WORKDIR /opt/aranet
USER 10001:10001
# Port the healthcheck probes: the plain ops listener (--metrics), which stays plain HTTP when
# --tls-cert puts the HTTP and gRPC ports under TLS. Set it when --metrics moves off 8081.
ENV HEALTHCHECK_PORT=8081
# HTTP (REST, OIP v2 REST), ops (/metrics, /healthz, /readyz) and gRPC.
EXPOSE 8080 8081 50051
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD ["/usr/local/bin/aranet-healthcheck"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/aranet"]
CMD ["serve", "--models", "/opt/aranet/models", "--metrics", "0.0.0.0:8081"]

# The runtime around a binary built on the host (`--target prebuilt`, the build context's
# `aranet`): deploy/container-check.sh builds it from the binary the tests built.
FROM runtime-base AS prebuilt
COPY aranet /usr/local/bin/aranet

# The default: the runtime around the binary built above.
FROM runtime-base AS runtime
COPY --from=builder /out/aranet /usr/local/bin/aranet

# The learner and worker binaries on a minimal Debian. The binaries are built on the
# host (`cargo build --release`) and staged by deploy/build-images.sh, so the image
# needs no Rust toolchain; the base image comes from deploy/base-image.sh where there
# is no registry, or from any registry: --build-arg BASE=debian:bookworm-slim.
ARG BASE=metapolicy-base:bookworm
FROM ${BASE}
LABEL org.metapolicy.image="learner-worker"

COPY learner worker /usr/local/bin/
# The paper's suite and configs, for `learner report` in a container (the report Jobs
# of deploy/kubernetes/report/).
COPY configs /opt/metapolicy/configs
RUN useradd --system --create-home --home-dir /home/metapolicy metapolicy \
    && mkdir -p /runs && chown metapolicy /runs
USER metapolicy
WORKDIR /home/metapolicy
ENV RUST_LOG=info
# The rollout service (the config's [service] listen).
EXPOSE 50051
CMD ["learner", "--help"]

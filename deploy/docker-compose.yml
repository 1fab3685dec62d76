# A local metapolicy cluster: one learner serving rollouts, N workers. The run's
# results land on the host in deploy/runs/ (METAPOLICY_RUNS to put them elsewhere);
# when the run is finished the learner and its workers exit 0.
#   deploy/build-images.sh                       # the image (and its base image)
#   mkdir -p deploy/runs
#   export METAPOLICY_USER="$(id -u):$(id -g)"   # the results are yours
#   docker-compose -f deploy/docker-compose.yml up --scale worker=4 --exit-code-from learner
#   docker-compose -f deploy/docker-compose.yml down
services:
  learner:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    # A restarted learner continues from its checkpoint; its workers find it again.
    command: ["learner", "--config", "/config/experiment.toml", "--resume-if-present"]
    env_file: [metapolicy.env]
    # Writes the host's results directory as its owner.
    user: ${METAPOLICY_USER:-1000:1000}
    volumes:
      - ${METAPOLICY_RUNS:-./runs}:/runs
      - ${METAPOLICY_CONFIG:-./cluster.toml}:/config/experiment.toml:ro
    # Prometheus metrics (the config's [service] metrics_listen), on the host's
    # loopback only.
    ports:
      - "127.0.0.1:${METAPOLICY_METRICS_PORT:-9464}:9464"
    healthcheck:
      # grpc.health.v1: SERVING while the run takes workers (a plaintext learner;
      # with [service.tls], add --ca-cert and connect to https://).
      test: ["CMD", "worker", "health", "--connect", "http://127.0.0.1:50051"]
      interval: 2s
      timeout: 2s
      retries: 60
    # A finished run exits 0 and stays down; a crash is restarted (and resumes), up
    # to 5 times: a learner that cannot start (say it cannot write deploy/runs: set
    # METAPOLICY_USER) does not loop for ever.
    restart: on-failure:5
    # SIGTERM finishes the iteration and writes a checkpoint.
    stop_grace_period: 60s

  worker:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    # --once: exit 0 when the learner says the run is finished (a learner that is
    # only restarted says it is not, and its workers wait for it).
    # --insecure: the token goes in plaintext, on this stack's private network
    # only (the rollout port is not published); for any other network serve TLS and
    # connect to https:// with --ca-cert.
    command: ["worker", "--connect", "http://learner:50051", "--threads", "1",
              "--status-file", "/tmp/worker-status", "--once", "--insecure"]
    env_file: [metapolicy.env]
    depends_on: [learner]
    healthcheck:
      # Healthy while connected: the status file is touched at every heartbeat.
      test: ["CMD", "bash", "-c", "test -n \"$$(find /tmp/worker-status -newermt '-15 seconds' 2>/dev/null)\""]
      interval: 5s
      timeout: 2s
      retries: 3
      start_period: 30s
    # A worker that crashes or exits non-zero is restarted; one whose run is finished
    # (exit 0), or that `docker stop`/`docker kill` stopped, stays down.
    restart: on-failure
    # SIGTERM: hand in the episodes in hand, then exit.
    stop_grace_period: 15s

# A local metapolicy cluster: one learner serving rollouts, N workers.
#   deploy/build-images.sh                       # the image (and its base image)
#   docker-compose -f deploy/docker-compose.yml up -d --scale worker=4
#   docker-compose -f deploy/docker-compose.yml logs -f learner
#   docker-compose -f deploy/docker-compose.yml down -v
services:
  learner:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    # A restarted learner continues from its checkpoint; its workers find it again.
    command: ["learner", "--config", "/config/experiment.toml", "--resume-if-present"]
    env_file: [metapolicy.env]
    volumes:
      - runs:/runs
      - ${METAPOLICY_CONFIG:-./cluster.toml}:/config/experiment.toml:ro
    healthcheck:
      # grpc.health.v1: SERVING while the run takes workers (a plaintext learner;
      # with [service.tls], add --ca-cert and connect to https://).
      test: ["CMD", "worker", "health", "--connect", "http://127.0.0.1:50051"]
      interval: 2s
      timeout: 2s
      retries: 60
    # A finished run exits 0 and stays down; a crash is restarted (and resumes).
    restart: on-failure
    # SIGTERM finishes the iteration and writes a checkpoint.
    stop_grace_period: 60s

  worker:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    command: ["worker", "--connect", "http://learner:50051", "--threads", "1",
              "--status-file", "/tmp/worker-status"]
    env_file: [metapolicy.env]
    depends_on: [learner]
    healthcheck:
      # Healthy while connected: the status file is touched at every heartbeat.
      test: ["CMD", "bash", "-c", "test -n \"$$(find /tmp/worker-status -newermt '-15 seconds' 2>/dev/null)\""]
      interval: 5s
      timeout: 2s
      retries: 3
      start_period: 30s
    restart: unless-stopped
    # SIGTERM: hand in the episodes in hand, then exit.
    stop_grace_period: 15s

volumes:
  runs:

# The metapolicy cluster as a Docker Swarm stack: one learner task, N worker tasks,
# on any number of Swarm nodes. The results land in METAPOLICY_RUNS on the node the
# learner runs on (it is placed on a manager: pin it where its results directory is).
#   deploy/build-images.sh                        # the image, on every node (or push it)
#   docker swarm init                              # once (a node of its own here)
#   printf %s "$(openssl rand -hex 16)" | docker secret create metapolicy_token -
#   mkdir -p deploy/runs && export METAPOLICY_RUNS="$PWD/deploy/runs" METAPOLICY_USER="$(id -u):$(id -g)"
#   docker stack deploy -c deploy/docker-stack.yml metapolicy
#   docker service scale metapolicy_worker=8      # while it runs
#   docker stack rm metapolicy
# See deploy/README.md ("Docker Swarm").
services:
  learner:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    # A rescheduled learner continues from its checkpoint; its workers find it again.
    command: ["learner", "--config", "/config/experiment.toml", "--resume-if-present"]
    environment:
      METAPOLICY_TOKEN_FILE: /run/secrets/metapolicy_token
      RUST_LOG: info
    secrets: [metapolicy_token]
    configs:
      - source: experiment
        target: /config/experiment.toml
    user: ${METAPOLICY_USER:-1000:1000}
    volumes:
      - type: bind
        source: ${METAPOLICY_RUNS:?set METAPOLICY_RUNS to the results directory (absolute)}
        target: /runs
    networks: [rollouts]
    healthcheck:
      test: ["CMD", "worker", "health", "--connect", "http://127.0.0.1:50051"]
      interval: 2s
      timeout: 2s
      retries: 60
    stop_grace_period: 60s
    deploy:
      # The workers reach the learner's task address: Swarm's virtual IPs do not
      # route on every kernel (nor on the one these files were tested on), DNS
      # round-robin needs none.
      endpoint_mode: dnsrr
      replicas: 1
      placement:
        constraints: ["node.role == manager"]
      # A finished run exits 0 and stays down; a crash is rescheduled and resumes,
      # up to 5 times.
      restart_policy:
        condition: on-failure
        delay: 2s
        max_attempts: 5

  worker:
    image: ${METAPOLICY_IMAGE:-metapolicy:local}
    # --insecure: the token goes in plaintext, on this stack's private network
    # only (the rollout port is not published); for any other network serve TLS and
    # connect to https:// with --ca-cert.
    command: ["worker", "--connect", "http://learner:50051", "--threads", "1",
              "--status-file", "/tmp/worker-status", "--once", "--insecure"]
    environment:
      METAPOLICY_TOKEN_FILE: /run/secrets/metapolicy_token
      RUST_LOG: info
    secrets: [metapolicy_token]
    networks: [rollouts]
    healthcheck:
      test: ["CMD", "bash", "-c", "test -n \"$$(find /tmp/worker-status -newermt '-15 seconds' 2>/dev/null)\""]
      interval: 5s
      timeout: 2s
      retries: 3
      start_period: 30s
    stop_grace_period: 15s
    deploy:
      replicas: ${METAPOLICY_WORKERS:-2}
      # A killed or crashed worker is replaced; one whose run is finished (exit 0,
      # `--once`) stays down.
      restart_policy:
        condition: on-failure
        delay: 1s

networks:
  rollouts:
    driver: overlay

secrets:
  metapolicy_token:
    external: true
    name: ${METAPOLICY_TOKEN_SECRET:-metapolicy_token}

configs:
  experiment:
    file: ${METAPOLICY_CONFIG:-./cluster.toml}
    name: ${METAPOLICY_CONFIG_NAME:-metapolicy_experiment}

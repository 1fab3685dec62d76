# The metapolicy cluster on Kubernetes: one learner (a Job: a finished run exits 0
# and stays down; a rescheduled one resumes from its PersistentVolumeClaim), its
# Service, N workers (a Deployment: `kubectl scale deployment/worker --replicas=8`),
# the token as a Secret (from base/token, see below). Render: `kubectl kustomize deploy/kubernetes`.
# TLS: add `components: [components/tls]` (see components/tls/). The paper's report
# spread over pods: deploy/kubernetes/report/. Checked offline only (deploy/README.md).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: metapolicy
labels:
  - pairs:
      app.kubernetes.io/part-of: metapolicy
    includeSelectors: false
resources:
  - namespace.yaml
  - learner.yaml
  - service.yaml
  - workers.yaml
# The shared token of the learner and its workers, mounted as a file
# (METAPOLICY_TOKEN_FILE), from a file no one ships: make it first,
#   openssl rand -hex 16 > deploy/kubernetes/base/token
# (git ignores it; without it, rendering stops at "token": no default token).
secretGenerator:
  - name: metapolicy-token
    files:
      - token
configMapGenerator:
  - name: metapolicy-experiment
    files:
      - experiment.toml
images:
  - name: metapolicy
    newName: metapolicy
    newTag: local

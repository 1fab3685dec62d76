# TLS for the rollout port: `components: [components/tls]` in the kustomization.
# Needs a Secret `metapolicy-tls` with tls.crt and tls.key (the learner's identity,
# its names including `learner`) and ca.crt (what the workers trust), e.g.
#   kubectl -n metapolicy create secret generic metapolicy-tls \
#     --from-file=tls.crt --from-file=tls.key --from-file=ca.crt
# Kubernetes' gRPC probes speak plaintext only: with TLS the learner's probes check
# the port is open, and the health service is for clients that trust the CA
# (`worker health --connect https://learner:50051 --ca-cert ca.crt`).
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
configMapGenerator:
  - name: metapolicy-experiment
    behavior: replace
    files:
      - experiment.toml=experiment-tls.toml
patches:
  - target:
      kind: Job
      name: learner
    patch: |-
      - op: add
        path: /spec/template/spec/volumes/-
        value: {name: tls, secret: {secretName: metapolicy-tls}}
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: {name: tls, mountPath: /tls, readOnly: true}
      - op: replace
        path: /spec/template/spec/containers/0/startupProbe
        value: {tcpSocket: {port: 50051}, periodSeconds: 10, failureThreshold: 360}
      - op: replace
        path: /spec/template/spec/containers/0/livenessProbe
        value: {tcpSocket: {port: 50051}, periodSeconds: 20, failureThreshold: 3}
      - op: replace
        path: /spec/template/spec/containers/0/readinessProbe
        value: {tcpSocket: {port: 50051}, periodSeconds: 5}
  - target:
      kind: Deployment
      name: worker
    patch: |-
      - op: add
        path: /spec/template/spec/volumes/-
        value: {name: tls, secret: {secretName: metapolicy-tls}}
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: {name: tls, mountPath: /tls, readOnly: true}
      - op: replace
        path: /spec/template/spec/containers/0/args
        value: ["worker", "--connect", "https://learner:50051", "--ca-cert", "/tls/ca.crt",
                "--threads", "1", "--status-file", "/tmp/worker-status"]

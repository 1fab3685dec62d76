# The metapolicy cluster on Kubernetes, as `kubectl apply -k deploy/kubernetes`
# deploys it: the base (base/), plaintext. TLS: overlays/tls/. The paper's report
# over many pods: report/. See deploy/README.md ("Kubernetes").
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - base

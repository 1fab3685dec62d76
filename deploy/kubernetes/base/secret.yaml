# The shared token of the learner and its workers (mounted as a file:
# METAPOLICY_TOKEN_FILE). Replace it before applying, e.g.
#   kubectl -n metapolicy create secret generic metapolicy-token \
#     --from-literal=token="$(openssl rand -hex 16)" --dry-run=client -o yaml > secret.yaml
apiVersion: v1
kind: Secret
metadata:
  name: metapolicy-token
type: Opaque
stringData:
  token: replace-me-before-applying

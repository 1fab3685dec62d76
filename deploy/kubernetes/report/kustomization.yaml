# The paper's report over many pods: an Indexed Job makes the suite's runs in N
# shards at once (`learner report --shard K/N`, each with its own --out on a shared
# ReadWriteMany volume), and a second Job writes the report from them once every
# shard is done (`learner report --merge`): the report made in one go. The suite and
# its configs are in the image (/opt/metapolicy/configs). To change N, set the
# shards Job's completions and parallelism and SHARDS in both Jobs.
#   kubectl apply -k deploy/kubernetes/report
#   kubectl -n metapolicy wait --for=condition=complete --timeout=24h job/report-merge
#   kubectl -n metapolicy cp <a pod with /reports mounted>:/reports/report ./report
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: metapolicy
labels:
  - pairs:
      app.kubernetes.io/part-of: metapolicy
    includeSelectors: false
resources:
  - namespace.yaml
  - reports.yaml
  - shards.yaml
  - merge.yaml
images:
  - name: metapolicy
    newName: metapolicy
    newTag: local

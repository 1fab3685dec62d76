# Where the shards write and the merge reads: shared by pods on several nodes, so
# ReadWriteMany (NFS, CephFS, EFS, Filestore...; set storageClassName to one).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: metapolicy-reports
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 20Gi

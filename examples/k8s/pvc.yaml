# The volume the shards write and the merge reads. ReadWriteMany, since
# the shards' pods may land on different nodes (use a storage class that
# offers it, such as NFS or CephFS).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: aucmdp-shards
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Gi

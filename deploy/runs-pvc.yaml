# The volume the RayJob's head writes its runs to (deploy/rayjob.yaml mounts it at
# /home/ray/runs), so that they outlive the Ray cluster; apply it once.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: formation-env-runs
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      storage: 10Gi

# A KubeRay RayJob for formation_env: KubeRay creates a Ray cluster (one head, sampler
# workers), runs the entrypoint as a Ray job on it, and deletes the cluster afterwards.
#
#   docker build -f deploy/Dockerfile -t REGISTRY/formation-env:0.1.0 .   # then push it
#   kubectl apply -f deploy/runs-pvc.yaml        # once: the volume the runs are written to
#   kubectl apply -f deploy/rayjob.yaml           # after setting the image below
#   kubectl logs -f job/formation-env-star6       # the submitter's log: the job's output
#
# The sampler workers offer the custom resource "sampler" (8 units each, one per CPU),
# which `--env-runner-resource sampler` asks for, so the env runners go to them; the
# driver (the RLlib learner) runs on the head. Checked against the RayJob CRD's required
# fields (KubeRay v1, ray.io/v1) and the package's own CLI parser
# (tests/test_deploy_configs.py); never applied to a Kubernetes cluster from this
# repository: the sizes are a starting point to adapt.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: formation-env-star6
spec:
  entrypoint: >-
    formation-env train --backend rllib --address auto --task Star6-v2
    --num-env-runners 30 --num-envs-per-runner 4 --env-runner-resource sampler
    --timesteps 5000000 --eval-every 10 --out /home/ray/runs
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams: {}
      template:
        spec:
          containers:
            - name: ray-head
              image: formation-env:0.1.0  # the image of deploy/Dockerfile, in your registry
              ports:
                - containerPort: 6379
                  name: gcs-server
                - containerPort: 8265
                  name: dashboard
                - containerPort: 10001
                  name: client
              resources:
                requests:
                  cpu: "4"
                  memory: 8Gi
                limits:
                  cpu: "4"
                  memory: 8Gi
              volumeMounts:
                - name: runs
                  mountPath: /home/ray/runs
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: formation-env-runs
    workerGroupSpecs:
      - groupName: sampler
        replicas: 4
        minReplicas: 1
        maxReplicas: 8
        rayStartParams:
          resources: '"{\"sampler\": 8}"'
        template:
          spec:
            containers:
              - name: ray-worker
                image: formation-env:0.1.0
                resources:
                  requests:
                    cpu: "8"
                    memory: 16Gi
                  limits:
                    cpu: "8"
                    memory: 16Gi

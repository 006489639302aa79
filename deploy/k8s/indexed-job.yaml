# gustsweep on Kubernetes: an Indexed Job runs one shard per completion index (index i runs shard
# i+1 of N) into a shared volume; deploy/k8s/merge-job.yaml merges them once this Job is complete:
#   kubectl apply -f deploy/k8s/indexed-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/gustsweep-shards
#   kubectl apply -f deploy/k8s/merge-job.yaml
# N appears three times (completions, parallelism at most N, and the shard argument): change them
# together. The volume claim `gustsweep-data` holds the scenario file and receives the results; the
# image is built from deploy/Dockerfile. A failed index is retried (backoffLimit); `sweep merge
# --check /data/out/shard-*/` lists shards still missing.
apiVersion: batch/v1
kind: Job
metadata:
  name: gustsweep-shards
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          image: gustsweep:latest
          command:
            - /bin/sh
            - -c
          args:
            - exec sweep --scenario /data/scenarios/large.toml --shard $((JOB_COMPLETION_INDEX + 1))/8 --out /data/out/shard-$((JOB_COMPLETION_INDEX + 1)) --threads 4 --quiet
          resources:
            requests:
              cpu: "4"
              memory: 4Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: gustsweep-data

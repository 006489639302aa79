# Merges the shards of deploy/k8s/indexed-job.yaml into /data/out/merged (run it once that Job is
# complete; `sweep merge` refuses a set with a shard missing or twice, or shards of different runs).
apiVersion: batch/v1
kind: Job
metadata:
  name: gustsweep-merge
spec:
  completions: 1
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: gustsweep:latest
          command:
            - /bin/sh
            - -c
          args:
            - exec sweep merge --quiet --out /data/out/merged /data/out/shard-*/
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: gustsweep-data

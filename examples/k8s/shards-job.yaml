# One shard of the sweep per index: Kubernetes sets JOB_COMPLETION_INDEX
# (0 to completions - 1) in each pod of an Indexed Job, and --shards must
# equal completions.
apiVersion: batch/v1
kind: Job
metadata:
  name: aucmdp-shards
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: shard
          image: aucmdp:latest
          imagePullPolicy: IfNotPresent
          command: ["scenario"]
          args:
            - run
            - /scenarios/setup-a.toml
            - --shard
            - k8s
            - --shards
            - "8"
            - --out
            - /shards
            - --threads
            - "2"
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: shards
              mountPath: /shards
      volumes:
        - name: shards
          persistentVolumeClaim:
            claimName: aucmdp-shards

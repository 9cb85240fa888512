# The merge, started once aucmdp-shards is complete
# (kubectl wait --for=condition=complete job/aucmdp-shards): the results
# go to the same volume, under /shards/results.
apiVersion: batch/v1
kind: Job
metadata:
  name: aucmdp-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: merge
          image: aucmdp:latest
          imagePullPolicy: IfNotPresent
          command: ["sh", "-c"]
          args:
            - >-
              mkdir -p /shards/results &&
              scenario merge /shards --json --out /shards/results > /shards/results/results.json &&
              scenario merge /shards --plot /shards/results/rewards.png > /shards/results/table.txt
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
          volumeMounts:
            - name: shards
              mountPath: /shards
      volumes:
        - name: shards
          persistentVolumeClaim:
            claimName: aucmdp-shards

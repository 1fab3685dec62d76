# Shard K of N on pod K-1 of an Indexed Job, two runs at a time (its CPU request).
# A pod that fails, or is stopped before its shard is done (exit 75), is restarted
# and goes on from the runs its shard already finished (the report reuses them); its
# basis policies are made in its own scratch directory (shards never race on a
# shared cache).
apiVersion: batch/v1
kind: Job
metadata:
  name: report-shards
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 8
  template:
    metadata:
      labels:
        app.kubernetes.io/name: report-shard
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      terminationGracePeriodSeconds: 60
      containers:
        - name: shard
          image: metapolicy
          workingDir: /scratch
          command: ["bash", "-c"]
          args:
            - >-
              exec learner report --config /opt/metapolicy/configs/paper/all.toml --jobs 2
              --shard "$((JOB_COMPLETION_INDEX + 1))/${SHARDS}"
              --out "/reports/shard-$((JOB_COMPLETION_INDEX + 1))"
          env:
            - name: SHARDS
              value: "4"
            - name: RUST_LOG
              value: info
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: reports
              mountPath: /reports
            - name: scratch
              mountPath: /scratch
      volumes:
        - name: reports
          persistentVolumeClaim:
            claimName: metapolicy-reports
        - name: scratch
          emptyDir: {}

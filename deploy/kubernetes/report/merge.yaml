# The report from the shards' runs, once every shard wrote its shard.json; it copies
# their runs into /reports/report and writes report.md and report.json there.
apiVersion: batch/v1
kind: Job
metadata:
  name: report-merge
spec:
  backoffLimit: 2
  # The shards' time and more: a shard that never finishes does not hold it for ever.
  activeDeadlineSeconds: 172800
  template:
    metadata:
      labels:
        app.kubernetes.io/name: report-merge
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      initContainers:
        - name: wait-for-shards
          image: metapolicy
          command: ["bash", "-c"]
          args:
            - >-
              until [ "$(ls /reports/shard-*/shard.json 2>/dev/null | wc -l)" -ge "${SHARDS}" ];
              do sleep 30; done
          env:
            - name: SHARDS
              value: "4"
          resources:
            requests:
              cpu: 10m
              memory: 16Mi
          volumeMounts:
            - name: reports
              mountPath: /reports
      containers:
        - name: merge
          image: metapolicy
          workingDir: /scratch
          command: ["bash", "-c"]
          args:
            - >-
              exec learner report --config /opt/metapolicy/configs/paper/all.toml
              --merge /reports/shard-* --out /reports/report
          env:
            - name: RUST_LOG
              value: info
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 4Gi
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

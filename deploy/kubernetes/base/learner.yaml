# The learner: a Job of one pod, so a finished run (exit 0) stays down, and a
# crash, a lost node or an eviction (a stop before the run is finished exits 75
# under `--resume-if-present`) reschedules it (backoffLimit), resuming from the
# checkpoint on its PersistentVolumeClaim.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: metapolicy-runs
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: learner
  labels:
    app.kubernetes.io/name: learner
spec:
  backoffLimit: 5
  template:
    metadata:
      labels:
        app.kubernetes.io/name: learner
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
      # SIGTERM finishes the iteration and writes a checkpoint.
      terminationGracePeriodSeconds: 60
      containers:
        - name: learner
          image: metapolicy
          args: ["learner", "--config", "/config/experiment.toml", "--resume-if-present"]
          env:
            - name: METAPOLICY_TOKEN_FILE
              value: /secrets/token/token
            - name: RUST_LOG
              value: info
          ports:
            - name: rollouts
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          # grpc.health.v1 on the rollout port: SERVING while the run takes workers.
          # The port opens once the basis policies are made: the startup probe allows
          # an hour for that before the liveness probe takes over.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 360
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 5
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: runs
              mountPath: /runs
            - name: experiment
              mountPath: /config
              readOnly: true
            - name: token
              mountPath: /secrets/token
              readOnly: true
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: metapolicy-runs
        - name: experiment
          configMap:
            name: metapolicy-experiment
        - name: token
          secret:
            secretName: metapolicy-token

# The rollout workers: `kubectl scale deployment/worker --replicas=N`, also while
# the run goes. A worker waits for the learner and reconnects by itself (from one
# run to the next, too); it is ready while connected (its status file is touched at
# every heartbeat). Scale to 0 when the learner's Job is complete.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: worker
  labels:
    app.kubernetes.io/name: worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
      # SIGTERM: hand in the episodes in hand, then exit.
      terminationGracePeriodSeconds: 15
      containers:
        - name: worker
          image: metapolicy
          # --insecure: the token in plaintext, inside the cluster network only;
          # the TLS overlay (components/tls) connects over https:// instead.
          args: ["worker", "--connect", "http://learner:50051", "--threads", "1",
                 "--status-file", "/tmp/worker-status", "--insecure"]
          env:
            - name: METAPOLICY_TOKEN_FILE
              value: /secrets/token/token
            - name: RUST_LOG
              value: info
          readinessProbe:
            exec:
              command: ["bash", "-c", "test -n \"$(find /tmp/worker-status -newermt '-15 seconds' 2>/dev/null)\""]
            periodSeconds: 5
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: token
              mountPath: /secrets/token
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: metapolicy-token

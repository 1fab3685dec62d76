# The learner's rollout port (gRPC: the Rollout service, grpc.health.v1, reflection)
# and its Prometheus metrics; workers connect to http://learner:50051.
apiVersion: v1
kind: Service
metadata:
  name: learner
spec:
  selector:
    app.kubernetes.io/name: learner
  ports:
    - name: rollouts
      port: 50051
      targetPort: rollouts
      appProtocol: grpc
    - name: metrics
      port: 9464
      targetPort: metrics

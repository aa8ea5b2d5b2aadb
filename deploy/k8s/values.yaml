# Helm values for the Dagster chart (not tested here; README "Scale-out"):
#   helm repo add dagster https://dagster-io.github.io/helm
#   helm install farmmap dagster/dagster -n farmmap --create-namespace -f deploy/k8s/values.yaml
# Settings to change are marked CHANGE. The image is this repository installed with `pip install .[cluster]
# dagster-k8s` (a Dockerfile FROM python:3.11-slim with libgl1 libegl1 libgomp1 libusb-1.0-0 from apt).
dagster-user-deployments:
  enabled: true
  deployments:
    - name: farmmap
      image:
        repository: registry.example.org/farmmap   # CHANGE: where you push the image
        tag: "0.1.0"                               # CHANGE: the image tag
        pullPolicy: IfNotPresent
      dagsterApiGrpcArgs: ["-m", "workflows.definitions"]
      port: 3030
      env:
        - {name: FARMMAP_PROFILE, value: k8s}
        - {name: FARMMAP_SURVEYS, value: /data/surveys}
        - {name: FARMMAP_WORK, value: /data/work}
        - {name: FARMMAP_STORE, value: "s3://farm-maps/store"}   # CHANGE: an fsspec URL or /data/maps
      volumes:
        - name: farm-data
          persistentVolumeClaim: {claimName: farmmap-data}   # CHANGE: a ReadWriteMany claim (NFS, EFS, CephFS)
      volumeMounts:
        - {name: farm-data, mountPath: /data}
      resources:
        requests: {cpu: 250m, memory: 512Mi}

runLauncher:
  type: K8sRunLauncher
  config:
    k8sRunLauncher:
      envVars: ["FARMMAP_PROFILE=k8s", "FARMMAP_SURVEYS=/data/surveys", "FARMMAP_WORK=/data/work",
                "FARMMAP_STORE=s3://farm-maps/store"]       # CHANGE with the store above
      volumes:
        - name: farm-data
          persistentVolumeClaim: {claimName: farmmap-data}
      volumeMounts:
        - {name: farm-data, mountPath: /data}
      runK8sConfig:
        containerConfig:
          resources:
            requests: {cpu: "1", memory: 2Gi}

dagsterDaemon:
  enabled: true               # the READY sensor and the nightly schedule
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator
    config:
      queuedRunCoordinator:
        maxConcurrentRuns: 4  # CHANGE: dates built at once

postgresql:
  enabled: true               # CHANGE to false with global.postgresqlSecretName for a managed Postgres
  postgresqlPassword: change-me   # CHANGE

dagsterWebserver:
  replicaCount: 1

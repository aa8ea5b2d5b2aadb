# The Kubernetes profile (documented in README "Scale-out"; not tested here): the Dagster Helm chart with
# deploy/k8s/values.yaml runs each run in a pod (K8sRunLauncher) and this profile's executor runs each step -- each
# SfM tile among them -- in a pod of its own (dagster-k8s's k8s_job_executor). The chart writes the instance's
# dagster.yaml (Postgres storage, the run launcher), so this profile brings none. Needs `pip install dagster-k8s`
# in the image, at the version that pairs with the image's dagster.
instance: {}
executor:
  k8s_job:
    max_concurrent: 8          # step pods at once per run (SfM tiles fan out up to this)
    step_k8s_config:
      container_config:
        resources:
          requests: {cpu: "2", memory: 4Gi}
          limits: {memory: 8Gi}

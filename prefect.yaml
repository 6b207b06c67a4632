# Deployments of ragrasp's flows, picked up by workers of the local process pool 'local-2' (scripts/prefect_local.sh).
# Each flow is named like its deployment, so runs are `prefect deployment run <name>/<name>`.
# Each entry flow loads its profile and runs its stage as the sub-flow `<name>-run` on the task runner of the
# profile's `execution` section (flows/runners.py); `-p runner=dask` / `-p dask_address=tcp://host:8786` override it.
name: ragrasp
prefect-version: 3.9.4
build: null
push: null
pull:
- prefect.deployments.steps.set_working_directory:
    directory: "{{ $PWD }}"
deployments:
- name: evaluate
  entrypoint: flows/evaluate.py:evaluate
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: full-pipeline
  entrypoint: flows/full_pipeline.py:full_pipeline
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: stage0-synthesize
  entrypoint: flows/stage0.py:stage0_synthesize
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: train-models
  entrypoint: flows/learning.py:train_models
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: stage1-collect
  entrypoint: flows/gai.py:stage1_collect
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: stage3-sample
  entrypoint: flows/gai.py:stage3_sample
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}
- name: stage2-das
  entrypoint: flows/das.py:stage2_das
  parameters: {profile: tiny}
  work_pool: {name: local-2, job_variables: {}}

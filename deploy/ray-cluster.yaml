# A Ray cluster on AWS for formation_env, for Ray's cluster launcher (`ray up`).
#
# Run from the repository root (file_mounts syncs the checkout "." to every node):
#   ray up deploy/ray-cluster.yaml
#   ray exec deploy/ray-cluster.yaml "formation-env train --backend rllib --address auto \
#       --task Star6-v2 --num-env-runners 30 --num-envs-per-runner 4 \
#       --env-runner-resource sampler --timesteps 5000000 --out runs/"
#   ray rsync-down deploy/ray-cluster.yaml runs/ runs/
#   ray down deploy/ray-cluster.yaml
#
# The head runs the driver (the RLlib learner, the evaluations); the sampler nodes offer the
# custom resource "sampler", one unit per vCPU, which `--env-runner-resource sampler` asks
# for, so the env runners go to them. Checked against Ray 2.61's own schema
# (tests/test_deploy_configs.py), never launched from this repository: the instance types,
# region and counts are a starting point to adapt.
cluster_name: formation-env

# Ray's token authentication: `ray up` creates a token and ships it to every node
auth_mode: token

max_workers: 8
idle_timeout_minutes: 10

provider:
  type: aws
  region: us-west-2
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    node_config:
      InstanceType: m5.2xlarge  # 8 vCPU: the driver, the learner, evaluation tasks
    resources: {}
  sampler:
    min_workers: 2
    max_workers: 8
    node_config:
      InstanceType: c5.4xlarge  # 16 vCPU
    resources:
      sampler: 16

head_node_type: head

# the repository checkout, synced to every node (run `ray up` from its root)
file_mounts:
  "~/formation_env": "."
rsync_exclude:
  - "**/.git"
  - "**/.venv*"
  - "**/.ci-venv*"
  - "**/__pycache__"
  - "runs/"
cluster_synced_files: []
file_mounts_sync_continuously: false

initialization_commands: []

# the same install on every node: Ray's version must match across the cluster and the laptop
# that runs `ray up`. torch first, as the README says (its torch range is then met).
setup_commands:
  - python3 -m venv ~/formation-venv
  - ~/formation-venv/bin/pip install --upgrade pip
  - ~/formation-venv/bin/pip install torch==2.13.0
  - cd ~/formation_env && ~/formation-venv/bin/pip install -e ".[rllib]" "ray[default]==2.61.0"
  - grep -q formation-venv ~/.bashrc || echo 'export PATH="$HOME/formation-venv/bin:$PATH"' >> ~/.bashrc
  - ~/formation-venv/bin/formation-env warmup
head_setup_commands:
  - ~/formation-venv/bin/pip install "boto3>=1.4.8"  # the autoscaler's AWS client
worker_setup_commands: []

# The dashboard stays on the head's loopback (Ray's default); `ray dashboard
# deploy/ray-cluster.yaml` forwards it over SSH.
head_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --head --port=6379 --object-manager-port=8076 --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076

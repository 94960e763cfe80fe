"""The cluster configurations in ``deploy/`` are valid for the tools that would launch them.

Nothing here launches a cluster (no cloud and no Kubernetes are reachable from the tests):

- ``deploy/ray-cluster.yaml`` (Ray's cluster launcher, ``ray up``) goes through the same
  two steps ``ray up`` runs before it launches anything: ``prepare_config`` (Ray's
  defaults for the provider merged in) and ``validate_config`` (Ray's own JSON schema,
  ``ray/autoscaler/ray-schema.json``, and its cross-field checks).
- ``deploy/rayjob.yaml`` (a KubeRay ``RayJob``) is checked against the fields that the
  RayJob CRD (``ray.io_rayjobs.yaml``, version ``ray.io/v1``) requires and knows: no
  KubeRay schema ships with any installed package, so the lists below were read from
  the CRD of KubeRay v1.7.0-rc.0; a field the CRD does not know would be dropped without
  a word by the Kubernetes API server, so unknown fields fail here.
- Each entrypoint's flags parse with the package's own command-line parser and pass the
  RLlib recipe's checks, and the env runners they ask for fit the sampler capacity.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import copy
import json
import re
import shlex
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")
yaml = pytest.importorskip("yaml")  # PyYAML, a dependency of Ray

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
#: the custom resource the sampler nodes offer and ``--env-runner-resource`` names
SAMPLER = "sampler"

# KubeRay's RayJob CRD, version ray.io/v1: the required lists and the known fields of each
# level this manifest uses (read from ray-operator/config/crd/bases/ray.io_rayjobs.yaml)
RAYCLUSTER_REQUIRED = {"headGroupSpec"}
HEAD_REQUIRED = {"template"}
WORKER_REQUIRED = {"groupName", "maxReplicas", "minReplicas", "template"}
POD_SPEC_REQUIRED = {"containers"}
CONTAINER_REQUIRED = {"name"}
SPEC_FIELDS = {
    "activeDeadlineSeconds", "backoffLimit", "clusterSelector", "deletionStrategy",
    "entrypoint", "entrypointNumCpus", "entrypointNumGpus", "entrypointResources", "jobId",
    "managedBy", "metadata", "preRunningDeadlineSeconds", "rayClusterSpec", "runtimeEnvYAML",
    "shutdownAfterJobFinishes", "submissionMode", "submitterConfig", "submitterPodTemplate",
    "suspend", "ttlSecondsAfterFinished",
}  # fmt: skip
RAYCLUSTER_FIELDS = {
    "authOptions", "autoscalerOptions", "enableInTreeAutoscaling", "gcsFaultToleranceOptions",
    "headGroupSpec", "headServiceAnnotations", "historyServerOptions", "managedBy",
    "networkPolicy", "rayVersion", "suspend", "tlsOptions", "upgradeStrategy",
    "workerGroupSpecs",
}  # fmt: skip
HEAD_FIELDS = {
    "enableIngress", "headService", "ingressOptions", "labels", "rayStartParams", "resources",
    "serviceType", "template",
}  # fmt: skip
WORKER_FIELDS = {
    "groupName", "idleTimeoutSeconds", "labels", "maxReplicas", "minReplicas", "numOfHosts",
    "priority", "rayStartParams", "replicas", "resources", "scaleStrategy", "suspend",
    "template",
}  # fmt: skip
#: a Kubernetes object name (RFC 1123 label; KubeRay derives longer names from it)
K8S_NAME = re.compile(r"^[a-z0-9]([-a-z0-9]*[a-z0-9])?$")


def _load(name: str) -> dict[str, Any]:
    return yaml.safe_load((DEPLOY / name).read_text(encoding="utf-8"))


def _rllib_args(entrypoint: str) -> Any:
    """The RLlib recipe's arguments from a ``formation-env train`` command line, through
    the package's own parser and checks (nothing runs)."""
    from formation_env.cli import _build_parser
    from formation_env.cli.commands.train import _rllib_args as from_namespace
    from formation_env.training.rllib_ppo import validate_args

    argv = shlex.split(entrypoint)
    assert argv[:2] == ["formation-env", "train"], entrypoint
    ns = _build_parser().parse_args(argv[1:])
    assert ns.backend == "rllib"
    args = from_namespace(ns)
    validate_args(args)
    return args


def _pinned_ray(text: str) -> str:
    """The Ray version a file pins (``ray[default]==X`` or ``rayproject/ray:X-``)."""
    found = set(re.findall(r"ray\[default\]==([0-9.]+)", text))
    found |= set(re.findall(r"rayproject/ray:([0-9.]+)-", text))
    assert len(found) == 1, found
    return found.pop()


# ---------------------------------------------------------------------------- ray up
def test_cluster_yaml_passes_rays_own_validation():
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = _load("ray-cluster.yaml")
    validate_config(prepare_config(copy.deepcopy(config)))  # what `ray up` checks first
    assert config["provider"]["type"] == "aws"
    assert config["auth_mode"] == "token"
    nodes = config["available_node_types"]
    assert nodes[config["head_node_type"]]["resources"].get(SAMPLER, 0) == 0
    samplers = [n for n in nodes.values() if n["resources"].get(SAMPLER, 0) > 0]
    assert samplers and all(n.get("min_workers", 0) >= 1 for n in samplers)
    assert "~/formation_env" in config["file_mounts"]
    assert config["file_mounts"]["~/formation_env"] == "."
    assert any('pip install -e ".[rllib]"' in c for c in config["setup_commands"])


def test_the_check_refuses_a_broken_cluster_yaml():
    """The schema check can fail: a custom resource must be an integer count."""
    import jsonschema
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = _load("ray-cluster.yaml")
    config["available_node_types"]["sampler"]["resources"][SAMPLER] = "16"
    with pytest.raises(jsonschema.ValidationError, match="is not of type 'integer'"):
        validate_config(prepare_config(config))


def test_pinned_ray_versions_agree_and_fit_the_extra():
    from packaging.requirements import Requirement

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    cluster = _pinned_ray((DEPLOY / "ray-cluster.yaml").read_text(encoding="utf-8"))
    image = _pinned_ray((DEPLOY / "Dockerfile").read_text(encoding="utf-8"))
    job = _load("rayjob.yaml")["spec"]["rayClusterSpec"]["rayVersion"]
    assert cluster == image == job
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    (spec,) = [r for r in extra["project"]["optional-dependencies"]["rllib"] if r.startswith("ray")]
    assert Requirement(spec).specifier.contains(job), (spec, job)


# ---------------------------------------------------------------------------- KubeRay
def _containers(template: dict[str, Any]) -> list[dict[str, Any]]:
    assert set(template) <= {"metadata", "spec"}
    pod = template["spec"]
    assert POD_SPEC_REQUIRED <= set(pod), pod
    for container in pod["containers"]:
        assert CONTAINER_REQUIRED <= set(container), container
        assert isinstance(container.get("image"), str) and container["image"]
    return pod["containers"]


def _ray_start_resources(params: dict[str, str]) -> dict[str, float]:
    """The custom resources of ``rayStartParams`` (KubeRay passes ``'"{...}"'`` on to
    ``ray start --resources``: a JSON object inside a quoted string)."""
    raw = params.get("resources")
    if raw is None:
        return {}
    assert raw.startswith('"') and raw.endswith('"'), raw
    return json.loads(json.loads(raw))


def test_rayjob_has_what_the_crd_requires():
    job = _load("rayjob.yaml")
    assert job["apiVersion"] == "ray.io/v1" and job["kind"] == "RayJob"
    assert K8S_NAME.match(job["metadata"]["name"]) and len(job["metadata"]["name"]) <= 47
    spec = job["spec"]
    assert set(spec) <= SPEC_FIELDS, set(spec) - SPEC_FIELDS
    assert isinstance(spec["entrypoint"], str)
    assert isinstance(spec.get("shutdownAfterJobFinishes", False), bool)
    assert isinstance(spec.get("ttlSecondsAfterFinished", 0), int)
    cluster = spec["rayClusterSpec"]
    assert RAYCLUSTER_REQUIRED <= set(cluster) <= RAYCLUSTER_FIELDS, set(cluster)
    head = cluster["headGroupSpec"]
    assert HEAD_REQUIRED <= set(head) <= HEAD_FIELDS, set(head)
    assert all(isinstance(v, str) for v in head.get("rayStartParams", {}).values())
    _containers(head["template"])
    assert cluster["workerGroupSpecs"], "no worker group"
    for group in cluster["workerGroupSpecs"]:
        assert WORKER_REQUIRED <= set(group) <= WORKER_FIELDS, set(group)
        assert all(isinstance(v, str) for v in group.get("rayStartParams", {}).values())
        lo, hi = group["minReplicas"], group["maxReplicas"]
        assert 0 <= lo <= group.get("replicas", lo) <= hi
        _containers(group["template"])


def test_rayjob_entrypoint_parses_and_fits_the_samplers():
    job = _load("rayjob.yaml")
    args = _rllib_args(job["spec"]["entrypoint"])
    assert args.address == "auto" and args.task == "Star6-v2"
    assert args.env_runner_resource == SAMPLER
    groups = job["spec"]["rayClusterSpec"]["workerGroupSpecs"]
    capacity = sum(
        group.get("replicas", group["minReplicas"])
        * _ray_start_resources(group.get("rayStartParams", {})).get(SAMPLER, 0)
        for group in groups
    )
    assert 1 <= args.num_env_runners <= capacity
    head_params = job["spec"]["rayClusterSpec"]["headGroupSpec"].get("rayStartParams", {})
    assert SAMPLER not in _ray_start_resources(head_params)  # runners stay off the head
    mounts = [
        m["mountPath"]
        for c in _containers(job["spec"]["rayClusterSpec"]["headGroupSpec"]["template"])
        for m in c.get("volumeMounts", [])
    ]
    assert args.out in mounts  # the runs outlive the cluster


def test_the_entrypoint_check_refuses_a_bad_flag():
    with pytest.raises(SystemExit):
        _rllib_args("formation-env train --backend rllib --num-env-runnerz 3")
    with pytest.raises(ValueError, match="num-env-runners"):
        _rllib_args("formation-env train --backend rllib --num-env-runners -1")

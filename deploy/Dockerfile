# The image of deploy/rayjob.yaml: Ray's own image with this checkout installed.
# Build from the repository root: docker build -f deploy/Dockerfile -t formation-env:0.1.0 .
# The Ray version must be the one the RayJob names (rayVersion) and the package accepts.
FROM rayproject/ray:2.61.0-py311-cpu
COPY --chown=ray:users . /home/ray/formation_env
WORKDIR /home/ray/formation_env
RUN pip install --no-cache-dir torch==2.13.0 \
    && pip install --no-cache-dir -e ".[rllib]" "ray[default]==2.61.0" \
    && formation-env warmup
WORKDIR /home/ray

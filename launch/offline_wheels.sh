#!/usr/bin/env bash
# Wheels for a machine with no internet whose Python already holds JAX, Flax, Optax, Orbax,
# NumPy, OpenCV, scikit-image, matplotlib and TensorBoard (a typical GPU image) but not the rest
# of drjax's dependencies: what launch/paper_offline.sh installs there.
#
#   bash launch/offline_wheels.sh DEST PYTHON    # e.g. .whl python3.12 (that machine's Python)
#
# The versions are those pip resolves for drjax here, in a scratch environment of PYTHON;
# a package with no wheel for that Python is built into one (pure-Python sdists).
set -euo pipefail
cd "$(dirname "$0")/.."
dest=${1:?"usage: $0 DEST PYTHON"}; python=${2:?"usage: $0 DEST PYTHON"}
LACKING="array-record cffi cryptography decorator dm-tree docstring-parser gcsfs google-api-core
google-auth google-auth-oauthlib google-cloud-core google-cloud-storage
google-cloud-storage-control google-crc32c google-resumable-media googleapis-common-protos grain
grpc-google-iam-v1 grpcio-status immutabledict importlib-resources ml-collections oauthlib
opentelemetry-api portpicker promise proto-plus pyasn1 pyasn1-modules pycparser
requests-oauthlib simple-parsing tensorboardx tensorflow-datasets tensorflow-metadata termcolor
toml tzdata"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
"$python" -m venv "$scratch/venv"
"$scratch/venv/bin/pip" install --quiet -e .
version=$("$scratch/venv/bin/python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
mkdir -p "$dest"
"$scratch/venv/bin/pip" list --format=freeze | while IFS='=' read -r name _ pinned; do
  normal=$(echo "$name" | tr 'A-Z_' 'a-z-')
  case " $(echo $LACKING) " in *" $normal "*) ;; *) continue ;; esac
  "$scratch/venv/bin/pip" download --quiet --no-deps --only-binary=:all: -d "$dest" \
      --python-version "$version" --implementation cp --platform manylinux_2_28_x86_64 \
      --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform any \
      "$name==$pinned" 2> /dev/null \
    || "$scratch/venv/bin/pip" wheel --quiet --no-deps -w "$dest" "$name==$pinned"
done
echo "$(ls "$dest"/*.whl | wc -l) wheels in $dest ($(du -sh "$dest" | cut -f1))"

"""The package's compiled descriptor is proto/environment.proto's."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2

from metapolicy_env._descriptor import FILE_DESCRIPTOR

TOOLS = Path(__file__).resolve().parent.parent / "tools" / "update_protocol.py"


def test_the_shipped_descriptor_is_the_proto_files() -> None:
    pytest.importorskip("grpc_tools")
    spec = importlib.util.spec_from_file_location("update_protocol", TOOLS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    compiled = descriptor_pb2.FileDescriptorProto.FromString(module.compiled_descriptor())
    shipped = descriptor_pb2.FileDescriptorProto.FromString(FILE_DESCRIPTOR)
    assert shipped == compiled, "proto/environment.proto changed: run python/tools/update_protocol.py"

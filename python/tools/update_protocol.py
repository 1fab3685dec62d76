"""Writes metapolicy_env/_descriptor.py from proto/environment.proto.

Run after changing the .proto (needs grpcio-tools):

    python python/tools/update_protocol.py

The package ships the compiled file descriptor instead of protoc's generated
modules: those pin the protobuf runtime to the generator's version, while message
classes built from a descriptor work with any protobuf >= 4.22.
"""

from __future__ import annotations

import base64
import os
import sys
import tempfile
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
PROTO_DIR = HERE.parent.parent / "proto"
TARGET = HERE.parent / "metapolicy_env" / "_descriptor.py"


def compiled_descriptor() -> bytes:
    """proto/environment.proto's FileDescriptorProto, serialized."""
    from google.protobuf import descriptor_pb2
    from grpc_tools import protoc

    with tempfile.TemporaryDirectory() as scratch:
        out = os.path.join(scratch, "set.bin")
        code = protoc.main(
            ["protoc", f"-I{PROTO_DIR}", f"--descriptor_set_out={out}", str(PROTO_DIR / "environment.proto")]
        )
        if code != 0:
            raise SystemExit(f"protoc failed on {PROTO_DIR / 'environment.proto'} (exit {code})")
        files = descriptor_pb2.FileDescriptorSet.FromString(Path(out).read_bytes())
    return files.file[0].SerializeToString()


def module_text(descriptor: bytes) -> str:
    encoded = "\n".join(
        f'    "{line}"' for line in textwrap.wrap(base64.b64encode(descriptor).decode(), 76)
    )
    return (
        '"""proto/environment.proto, compiled (written by python/tools/update_protocol.py)."""\n\n'
        "import base64\n\n"
        "FILE_DESCRIPTOR = base64.b64decode(\n"
        f"{encoded}\n"
        ")\n"
    )


def main() -> int:
    TARGET.write_text(module_text(compiled_descriptor()))
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

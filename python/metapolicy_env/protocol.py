"""The environment protocol's messages and its constants (proto/environment.proto).

The message classes are built from the compiled file descriptor that ships with the
package (``_descriptor.py``), so no generated code pins the protobuf runtime.
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from ._descriptor import FILE_DESCRIPTOR

#: The version of proto/environment.proto this package speaks; a worker that says
#: another in its hello is refused.
PROTOCOL_VERSION = 1

PACKAGE = "metapolicy.environment.v1"
#: The one method of the service: a bidirectional stream per session.
SESSION_METHOD = f"/{PACKAGE}.Environment/Session"

#: Largest message either side sends (the Rust side's limit too).
MAX_MESSAGE_BYTES = 16 << 20

_pool = descriptor_pool.DescriptorPool()
_pool.Add(descriptor_pb2.FileDescriptorProto.FromString(FILE_DESCRIPTOR))


def _message(name: str) -> Any:
    return message_factory.GetMessageClass(_pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))


EnvironmentRequest = _message("EnvironmentRequest")
EnvironmentReply = _message("EnvironmentReply")
Hello = _message("Hello")
Reset = _message("Reset")
Step = _message("Step")
Action = _message("Action")
Vector = _message("Vector")
Spec = _message("Spec")
Bounds = _message("Bounds")
ActionSpace = _message("ActionSpace")
Observation = _message("Observation")

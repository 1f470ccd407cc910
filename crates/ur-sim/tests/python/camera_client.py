"""gRPC's own Python client against the simulated camera, knowing nothing of our
.proto files: it discovers the API by server reflection (as grpcurl does), builds the
message classes from the descriptors the server sends, and calls it.

usage: camera_client.py HOST:PORT   (prints one JSON line)
"""
import json
import sys

import grpc
from google.protobuf import descriptor_pool, message_factory
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase

channel = grpc.insecure_channel(sys.argv[1], options=[("grpc.max_receive_message_length", 64 << 20)])
database = ProtoReflectionDescriptorDatabase(channel)
pool = descriptor_pool.DescriptorPool(database)
service = pool.FindServiceByName("pr3.v1.CameraService")


def call(method_name, **fields):
    method = service.FindMethodByName(method_name)
    request = message_factory.GetMessageClass(method.input_type)
    response = message_factory.GetMessageClass(method.output_type)
    rpc = channel.unary_unary(
        f"/{service.full_name}/{method.name}",
        request_serializer=request.SerializeToString,
        response_deserializer=response.FromString,
    )
    return rpc(request(**fields), timeout=10)


out = {"services": sorted(database.get_services())}
capture = call("Capture", encoding=pool.FindEnumTypeByName("pr3.v1.ImageEncoding").values_by_name["IMAGE_ENCODING_JPEG"].number)
out["capture"] = {
    "width": capture.image.width,
    "height": capture.image.height,
    "encoding": capture.image.encoding,
    "bytes": len(capture.image.data),
    "magic": capture.image.data[:3].hex(),
    "capture_time_s": capture.capture_time.seconds,
    "frame_number": capture.frame_number,
}
info = call("GetCameraInfo")
out["info"] = {"fx": info.intrinsics.fx, "cy": info.intrinsics.cy, "name": info.name}
try:
    call("Capture", encoding=7)
    out["bad_request"] = "accepted"
except grpc.RpcError as e:
    out["bad_request"] = {"code": e.code().name, "details": e.details()}
print(json.dumps(out))

"""A subscription whose callback also gets the sending publisher's GID.

rclpy 7.1.6 (Jazzy) hands a callback ``MessageInfo`` without the publisher's GID (it came
with ros2/rclpy#1466, after 7.1.6), although rcl has it for every message
(``rmw_message_info_t.publisher_gid``). :class:`SenderSubscription` takes the message itself,
through ``rcl_take_serialized_message`` with the message info, as a
:class:`rclpy.waitable.Waitable` of the node: it works with every executor, and the GID
matches ``Node.get_publishers_info_by_topic(topic)[k].endpoint_gid`` (the same 16 bytes).
The message is deserialized with rclpy's own ``deserialize_message``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.type_support import check_is_valid_msg_type
from rclpy.waitable import NumberOfEntities, Waitable

from multicam_common.errors import MulticamError

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE in Jazzy's rmw/types.h
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # nothing to take (another take got it first)
INITIAL_BUFFER_BYTES = 256  # grown by the middleware when a message is larger


class SenderError(MulticamError, RuntimeError):
    """rcl could not be reached or a take failed (the message names the call and code)."""


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [
        ("source_timestamp", ctypes.c_int64),
        ("received_timestamp", ctypes.c_int64),
        ("publication_sequence_number", ctypes.c_uint64),
        ("reception_sequence_number", ctypes.c_uint64),
        ("publisher_gid", _Gid),
        ("from_intra_process", ctypes.c_bool),
    ]


class _Allocator(ctypes.Structure):  # rcutils_allocator_t
    _fields_ = [
        (name, ctypes.c_void_p)
        for name in ("allocate", "deallocate", "reallocate", "zero_allocate", "state")
    ]


class _SerializedMessage(ctypes.Structure):  # rcutils_uint8_array_t
    _fields_ = [
        ("buffer", ctypes.POINTER(ctypes.c_uint8)),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", _Allocator),
    ]


_LIBRARIES: dict[str, ctypes.CDLL] = {}


def _rcl() -> tuple[ctypes.CDLL, ctypes.CDLL]:
    """librcl and librcutils, as rclpy already loaded them (dlopen finds them by name)."""
    if not _LIBRARIES:
        try:
            rcl, rcutils = ctypes.CDLL("librcl.so"), ctypes.CDLL("librcutils.so")
        except OSError as error:
            message = f"cannot load rcl for sender-checked subscriptions: {error}"
            raise SenderError(message) from None
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        serialized = ctypes.POINTER(_SerializedMessage)
        rcutils.rcutils_uint8_array_init.argtypes = [
            serialized,
            ctypes.c_size_t,
            ctypes.POINTER(_Allocator),
        ]
        rcutils.rcutils_uint8_array_fini.argtypes = [serialized]
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p,
            serialized,
            ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p,
        ]
        _LIBRARIES.update(rcl=rcl, rcutils=rcutils)
    return _LIBRARIES["rcl"], _LIBRARIES["rcutils"]


class SenderSubscription(Waitable):
    """``callback(message, publisher_gid: bytes)`` for every message on ``topic`` (with
    ``raw``: the message's CDR bytes, as ``create_subscription(..., raw=True)`` gives)."""

    def __init__(
        self,
        node: Node,
        kind: type,
        topic: str,
        qos: QoSProfile,
        callback: Callable[[Any, bytes], None],
        raw: bool = False,
    ) -> None:
        super().__init__(node.default_callback_group)
        self.node, self.kind, self.topic, self.callback = node, kind, topic, callback
        self.raw = raw  # hand the callback the CDR bytes, not the deserialized message
        self._rcl, rcutils = _rcl()
        check_is_valid_msg_type(kind)  # imports the type support
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, kind, topic, qos.get_c_qos_profile())
        self._serialized = _SerializedMessage()
        allocator = rcutils.rcutils_get_default_allocator()
        code = rcutils.rcutils_uint8_array_init(
            ctypes.byref(self._serialized), INITIAL_BUFFER_BYTES, ctypes.byref(allocator)
        )
        if code != RCL_RET_OK:
            raise SenderError(f"rcutils_uint8_array_init returned {code}")
        self._info = _MessageInfo()
        self._index: int | None = None
        node.add_waitable(self)

    def get_publisher_count(self) -> int:
        """The publishers this subscription has matched (rclpy's Subscription's count)."""
        with self.handle:
            return self.handle.get_publisher_count()

    # --- Waitable: one subscription in the wait set -----------------------------------------
    def __enter__(self) -> None:
        self.handle.__enter__()

    def __exit__(self, *exc_info: object) -> None:
        self.handle.__exit__(*exc_info)

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        self._index = wait_set.add_subscription(self.handle)

    def is_ready(self, wait_set: Any) -> bool:
        return self._index is not None and wait_set.is_ready("subscription", self._index)

    def take_data(self) -> tuple[Any, bytes] | None:
        code = self._rcl.rcl_take_serialized_message(
            self.handle.pointer, ctypes.byref(self._serialized), ctypes.byref(self._info), None
        )
        if code == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if code != RCL_RET_OK:
            raise SenderError(f"rcl_take_serialized_message on {self.topic} returned {code}")
        data = ctypes.string_at(self._serialized.buffer, self._serialized.buffer_length)
        gid = bytes(self._info.publisher_gid.data)
        return (data, gid) if self.raw else (deserialize_message(data, self.kind), gid)

    async def execute(self, taken: tuple[Any, bytes] | None) -> None:
        if taken is not None:
            self.callback(*taken)

    def destroy(self) -> None:
        self.node.remove_waitable(self)
        self.handle.destroy_when_not_in_use()
        _rcl()[1].rcutils_uint8_array_fini(ctypes.byref(self._serialized))

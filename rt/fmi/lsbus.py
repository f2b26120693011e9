"""FMI-LS-BUS 1.0.0 CAN bus operations (Network Abstraction, "low cut") as bytes: the operations the
layered standard's headers fmi3LsBusCan.h / fmi3LsBus.h define, packed little-endian without padding.

    ops = transmit(0x020, b"\\x38\\xff\\xac\\x0d\\x55\\x98") + confirm(0x040)
    for op in parse(ops): op.code, op.id, op.data, ...

Operation header: OP code (4 bytes), total length (4 bytes); then the arguments. A buffer that does not
parse (unknown code, a length that does not fit) raises `FormatError` with the offending bytes, which a
bus simulation answers with a Format Error operation.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

OP_FORMAT_ERROR = 0x0001
OP_CAN_TRANSMIT = 0x0010
OP_CANFD_TRANSMIT = 0x0011
OP_CANXL_TRANSMIT = 0x0012
OP_CONFIRM = 0x0020
OP_ARBITRATION_LOST = 0x0030
OP_BUS_ERROR = 0x0031
OP_CONFIGURATION = 0x0040
OP_STATUS = 0x0041
OP_WAKEUP = 0x0042

STATUS_ERROR_ACTIVE, STATUS_ERROR_PASSIVE, STATUS_BUS_OFF = 1, 2, 3
STATUS_NAMES = {1: "error-active", 2: "error-passive", 3: "bus-off"}
ERR_BIT, ERR_BIT_STUFFING, ERR_FORM, ERR_CRC, ERR_ACK, ERR_BROKEN_ERROR_FRAME = 1, 2, 3, 4, 5, 6
FLAG_PRIMARY, FLAG_SECONDARY = 1, 2
CONFIG_CAN_BAUDRATE, CONFIG_CANFD_BAUDRATE, CONFIG_CANXL_BAUDRATE, CONFIG_ARBITRATION_LOST_BEHAVIOR = 1, 2, 3, 4

_HDR = struct.Struct("<II")
_TX = struct.Struct("<IBBH")            # id, ide, rtr, data length
_FD = struct.Struct("<IBBBH")           # id, ide, brs, esi, data length
_XL = struct.Struct("<IBBBBIH")         # id, ide, sec, sdt, vcid, af, data length
_FIXED = {OP_CONFIRM: 12, OP_ARBITRATION_LOST: 12, OP_BUS_ERROR: 15, OP_STATUS: 9, OP_WAKEUP: 8}


class FormatError(ValueError):
    """A buffer of operations that does not parse; `data` holds the bytes of the bad operation."""

    def __init__(self, text: str, data: bytes):
        super().__init__(text)
        self.data = data


@dataclass(frozen=True, slots=True)
class Op:
    code: int
    id: int = 0
    data: bytes = b""
    ide: bool = False
    rtr: bool = False
    error_code: int = 0
    error_flag: int = 0
    is_sender: bool = False
    status: int = 0
    parameter: int = 0
    value: int = 0


def _op(code: int, body: bytes) -> bytes:
    return _HDR.pack(code, _HDR.size + len(body)) + body


def transmit(can_id: int, data: bytes, *, ide: bool = False, rtr: bool = False) -> bytes:
    """A CAN Transmit operation (classic CAN: at most 8 data bytes)."""
    data = bytes(data)
    return _op(OP_CAN_TRANSMIT, _TX.pack(int(can_id), int(ide), int(rtr), len(data)) + data)


def confirm(can_id: int) -> bytes:
    return _op(OP_CONFIRM, struct.pack("<I", int(can_id)))


def arbitration_lost(can_id: int) -> bytes:
    return _op(OP_ARBITRATION_LOST, struct.pack("<I", int(can_id)))


def bus_error(can_id: int, error_code: int, error_flag: int, is_sender: bool) -> bytes:
    return _op(OP_BUS_ERROR, struct.pack("<IBBB", int(can_id), int(error_code), int(error_flag), int(is_sender)))


def status(kind: int) -> bytes:
    return _op(OP_STATUS, struct.pack("<B", int(kind)))


def configuration_baudrate(baudrate: int, parameter: int = CONFIG_CAN_BAUDRATE) -> bytes:
    return _op(OP_CONFIGURATION, struct.pack("<BI", parameter, int(baudrate)))


def format_error(data: bytes) -> bytes:
    data = bytes(data)[:0xFFFF]
    return _op(OP_FORMAT_ERROR, struct.pack("<H", len(data)) + data)


def _body(code: int, body: bytes, raw: bytes) -> Op:
    if code == OP_CAN_TRANSMIT:
        cid, ide, rtr, n = _TX.unpack_from(body)
        data = body[_TX.size:]
        if len(data) != n:
            raise FormatError(f"CAN Transmit: data length {n} but {len(data)} bytes", raw)
        return Op(code, cid, data, bool(ide), bool(rtr))
    if code in (OP_CANFD_TRANSMIT, OP_CANXL_TRANSMIT):
        st = _FD if code == OP_CANFD_TRANSMIT else _XL
        fields = st.unpack_from(body)
        data = body[st.size:]
        if len(data) != fields[-1]:
            raise FormatError(f"operation 0x{code:02x}: data length {fields[-1]} but {len(data)} bytes", raw)
        return Op(code, fields[0], data, bool(fields[1]))
    if code in (OP_CONFIRM, OP_ARBITRATION_LOST):
        return Op(code, struct.unpack_from("<I", body)[0])
    if code == OP_BUS_ERROR:
        cid, ec, ef, snd = struct.unpack_from("<IBBB", body)
        return Op(code, cid, error_code=ec, error_flag=ef, is_sender=bool(snd))
    if code == OP_STATUS:
        return Op(code, status=body[0])
    if code == OP_CONFIGURATION:
        par = body[0]
        val = struct.unpack_from("<I", body, 1)[0] if par in (1, 2, 3) and len(body) >= 5 else (body[1] if len(body) > 1 else 0)
        return Op(code, parameter=par, value=val)
    if code == OP_FORMAT_ERROR:
        n = struct.unpack_from("<H", body)[0]
        return Op(code, data=body[2:2 + n])
    if code == OP_WAKEUP:
        return Op(code)
    raise FormatError(f"unknown operation code 0x{code:04x}", raw)


_MIN = {OP_CAN_TRANSMIT: 16, OP_CANFD_TRANSMIT: 17, OP_CANXL_TRANSMIT: 22, OP_CONFIGURATION: 10, OP_FORMAT_ERROR: 10}


def parse(buf: bytes) -> list[Op]:
    """The operations of a Tx/Rx_Data buffer, in order; FormatError for the first that does not parse
    (the operations before it are in `FormatError.ops`)."""
    out: list[Op] = []
    buf = bytes(buf or b"")
    i = 0
    while i < len(buf):
        if len(buf) - i < _HDR.size:
            raise _bad(out, "a truncated operation header", buf[i:])
        code, length = _HDR.unpack_from(buf, i)
        want = _FIXED.get(code) or _MIN.get(code)
        if length < _HDR.size or i + length > len(buf) or (want is not None and (
                length != want if code in _FIXED else length < want)):
            raise _bad(out, f"operation 0x{code:04x} with length {length}", buf[i:i + max(length, _HDR.size)])
        raw = buf[i:i + length]
        try:
            out.append(_body(code, raw[_HDR.size:], raw))
        except FormatError as exc:
            raise _bad(out, str(exc), raw) from None
        except struct.error:
            raise _bad(out, f"operation 0x{code:04x}: short arguments", raw) from None
        i += length
    return out


def _bad(ops: list, text: str, data: bytes) -> FormatError:
    e = FormatError(text, data)
    e.ops = list(ops)
    return e

"""How many bytes a TCP socket has sent that the peer has not acknowledged yet (Linux)."""

import fcntl
import struct
import termios

_SIOCOUTQ = termios.TIOCOUTQ  # the same request number as SIOCOUTQ on Linux


def unpack_outq(sock) -> int:
    return struct.unpack("i", fcntl.ioctl(sock.fileno(), _SIOCOUTQ, b"\0\0\0\0"))[0]

"""A misbehaving agent for the endpoint's tests: MODE=garbage answers the handshake and then
sends a non-map item; MODE=silent answers the handshake and then never answers again;
MODE=stalled answers through episode_start and then reads nothing more (what the robot
sends next stays in the pipe); MODE=int-compat answers with a topic message whose ``compat`` is a number; MODE=huge starts a
300 MiB message (and sends 8 MiB of it)."""

import os
import sys
import time

import cbor2

mode = sys.argv[1]
path_out = os.environ["AIDONODE_DATA_OUT"].removeprefix("fifo:")
if not os.path.exists(path_out):
    os.mkfifo(path_out)
fin = open(os.environ["AIDONODE_DATA_IN"], "rb")
fout = open(path_out, "wb")
decoder = cbor2.CBORDecoder(fin)
decoder.decode()  # capabilities
for item in ({"control": "understood"}, {"control": "capabilities", "data": {"z2": {}}}, {"control": "over"}):
    fout.write(cbor2.dumps(item))
fout.flush()
decoder.decode()  # seed
fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps({"control": "over"}))
fout.flush()
decoder.decode()  # episode_start
if mode == "stalled":
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps({"control": "over"}))
    fout.flush()
elif mode == "garbage":
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps([1, 2, 3]))
    fout.flush()
elif mode == "int-compat":
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps({"compat": 2, "topic": "x", "data": 1})
               + cbor2.dumps({"control": "over"}))
    fout.flush()
    decoder.decode()  # observations
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps({"control": "over"}))
    fout.flush()
    decoder.decode()  # get_commands
    commands = {"wheels": {"motor_left": 0.5, "motor_right": 0.5}}
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps({"compat": 2, "topic": "commands", "data": commands})
               + cbor2.dumps({"control": "over"}))
    fout.flush()
elif mode == "huge":
    fout.write(cbor2.dumps({"control": "understood"}) + b"\x5b" + (300 * 2**20).to_bytes(8, "big"))
    fout.flush()
    try:
        for _ in range(8):
            fout.write(bytes(2**20))
            fout.flush()
    except BrokenPipeError:
        pass
time.sleep(30)

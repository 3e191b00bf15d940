"""A misbehaving agent for the endpoint's tests: MODE=garbage answers the handshake and then
sends a non-map item; MODE=silent answers the handshake and then never answers again."""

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
if mode == "garbage":
    fout.write(cbor2.dumps({"control": "understood"}) + cbor2.dumps([1, 2, 3]))
    fout.flush()
time.sleep(30)

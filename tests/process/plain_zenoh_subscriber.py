"""A plain Zenoh client, as a user would write one from the README: zenoh-python and a
MessagePack decoder only, no project code (issue 15). Subscribes to KEY on ENDPOINT (the
Zenoh defaults otherwise: peer mode; KEY may be several, comma-separated) and prints one
JSON line per sample, its fields named by the README's schema table, until SECONDS have
passed.

    python plain_zenoh_subscriber.py ENDPOINT KEY[,KEY...] SECONDS
"""

import json
import sys
import threading
import time

import msgspec  # any MessagePack decoder would do
import zenoh

# The README's table: every per-tick stream is a MessagePack array, header then fields.
HEADER = ["tick", "t_us", "pub_ns"]
FIELDS = {
    "Attitude/1": ["phi_rad", "theta_rad", "psi_rad", "dphi_radps", "dtheta_radps",
                   "dpsi_radps"],
    "Position/1": ["x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"],
}


def main() -> None:
    endpoint, keys, seconds = sys.argv[1], sys.argv[2].split(","), float(sys.argv[3])
    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))

    printing = threading.Lock()  # each subscriber calls back on a thread of its own

    def on_sample(s: "zenoh.Sample") -> None:
        enc = str(s.encoding)  # application/msgpack;Attitude/1
        schema = enc.split(";", 1)[1] if ";" in enc else enc
        values = msgspec.msgpack.decode(s.payload.to_bytes())
        names = HEADER + FIELDS.get(schema, [])
        doc = dict(zip(names, values, strict=True)) if len(names) == len(values) \
            else {"raw": values}
        line = json.dumps({"key": str(s.key_expr), "encoding": enc, **doc})
        with printing:
            print(line, flush=True)

    with zenoh.open(conf) as session:
        subscribers = [session.declare_subscriber(key, on_sample) for key in keys]
        print(f"READY {len(subscribers)}", flush=True)
        time.sleep(seconds)


if __name__ == "__main__":
    main()

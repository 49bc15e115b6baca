#!/usr/bin/env python3
"""Reads an MCAP file with the `mcap` package (independent of the Rust writer) and prints JSON:
its channels (topic, message encoding, schema name and encoding), the metadata records, and per
channel the message count, first and last log_time, publish_time mismatches, the first
message decoded, and the foxglove.Log messages' levels and texts.

Usage: read_mcap.py FILE.mcap
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            channels[ch.topic] = {
                "message_encoding": ch.message_encoding,
                "schema_name": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "schema": json.loads(schema.data) if schema else None,
                "count": 0,
                "first_log_time": None,
                "last_log_time": None,
                "publish_time_differs": 0,
                "first_message": None,
                "log": [],
            }
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        ordered = True
        previous = None
        # File order, not the index's: checks that the file is written in time order.
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            c = channels[channel.topic]
            c["count"] += 1
            if c["first_log_time"] is None:
                c["first_log_time"] = message.log_time
                c["first_message"] = json.loads(message.data)
            c["last_log_time"] = message.log_time
            if message.publish_time != message.log_time:
                c["publish_time_differs"] += 1
            if previous is not None and message.log_time < previous:
                ordered = False
            previous = message.log_time
            if c["schema_name"] == "foxglove.Log":
                m = json.loads(message.data)
                c["log"].append([m["level"], m["message"]])
        stats = summary.statistics
        print(
            json.dumps(
                {
                    "channels": channels,
                    "metadata": metadata,
                    "in_time_order": ordered,
                    "message_count": stats.message_count if stats else None,
                }
            )
        )


if __name__ == "__main__":
    main(sys.argv[1])

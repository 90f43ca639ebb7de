"""MCAP logs: the robots' black box and the ground station's recording, and reading them back.

writer.py writes JSON messages with JSON-Schema channels and bounded loss on a kill;
rotation.py splits long sessions into numbered files; reader.py reads indexed when the file
is intact and streaming otherwise, recovering every complete record.
"""

"""The `mada` commands (`cli.main`, the console script ``mada``): one module per command.

    cli           the command line: parses, dispatches, turns a user error into one line and exit 2
    mission_cmd   `mada mission` and `mada offline`: in one process
    launcher      `mada up`: the mission as separate processes over Zenoh (with `access`, the router's
                  ACL and per-run credentials, and `cpu_latency`, the PM QoS hold)
    sweep         `mada sweep`: an experiment grid of missions
    bench         `mada bench`: timings
    progress      the progress lines of the long commands

A command may import the runtime (``services.runtime``: the mission options, the output files, the
Zenoh node); no process (``services/<name>/``) and no runtime module imports a command
(`tests/test_import_graph.py`).
"""

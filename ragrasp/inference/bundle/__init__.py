"""Model bundles: a finished run's inference models as plain, checksummed files (`ragrasp bundle`).

`pack.make_bundle` writes one, `load.open_bundle` / `load.load_bundle` read one back for `ragrasp grasp` /
`serve`, `files` holds the layout and the sha256 check; `cli` (stdlib only) registers the command.
"""

"""The browser's 3D grasp viewer, shared by the HTML run report (`ragrasp.reports.html_report`) and
`ragrasp serve`'s ``/view`` page (`ragrasp.inference.serve_view`): scene payloads and the JavaScript
files (`ragrasp.viewer.assets`, ``app/viewer.js``). A room of its own so neither user depends on the other."""

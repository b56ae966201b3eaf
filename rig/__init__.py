"""Rig side of flexhil: configuration, link, console, orchestration, reports and the hil CLI."""

"""Fleets of forklifts sharing the UWB channel: channel access (TDMA, ALOHA), fleet replays and
campaigns (docs/fleet.md)."""

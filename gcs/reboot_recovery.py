"""Drones that reboot before the start, a part of :class:`gcs.workflow.ShowWorkflow`: a reboot loses the start
time and the authorisation, so the drone's show file is checked and its parameters and start time set again."""

from __future__ import annotations

import asyncio
import logging

from fleet.mavlink import params as P
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.ftp import FtpError, mavftp_crc32
from fleet.state import DroneId
from gcs.ftp import FtpClient
from gcs.mapping import SlotMapping
from gcs.preflight import boot_instant_s
from gcs.upload import upload_fleet

log = logging.getLogger("droneshow.workflow")

REARM_MARGIN_S = 1.0
"""A drone that rebooted during the countdown is armed again only if at least this long remains before the start."""


class RebootRecovery:
    """Recheck, set again and re-arm drones that rebooted after their upload."""

    def _note_boot_instants(self, drones: list[DroneId]) -> None:
        for drone in drones:
            booted_s = boot_instant_s(self.link.fleet[drone])
            if booted_s is not None:
                self.booted_at_upload_s[drone] = booted_s

    async def recheck_rebooted(self, drones: list[DroneId], mapping: SlotMapping, start_gps_s: float) -> list[DroneId]:
        """After a reboot before the start: check each drone's show file and landing bundle (CalcFileCRC32;
        uploaded again if it differs), set its show parameters and the show's start time again; returns the drones that took all."""
        self.phase = "recheck"
        self.say(f"{len(drones)} drones rebooted since the upload: checking their show files, setting their parameters again")
        for drone in drones:  # what failed on them before the reboot (a parameter, the start time) is set again now
            self.result.failures.pop(str(drone), None)
        await self._request_streams(drones)  # a reboot resets the rates
        files = {drone: self.assets.files[mapping.slots[drone]] for drone in drones}
        crcs = await asyncio.gather(*(self._file_crc(drone) for drone in drones))
        differing = {drone: data for (drone, data), crc in zip(files.items(), crcs) if crc != mavftp_crc32(data)}
        intact = [drone for drone in drones if drone not in differing]
        if differing:
            self.say(f"{len(differing)} show files differ after the reboot: uploading them again")
            upload = await upload_fleet(self.link, differing, self.options.upload, path=self.show_file_path)
            for drone, reason in upload.failures.items():
                self.result.fail(drone, reason)
            intact += upload.verified
        await self.recheck_bundles(mapping, intact)
        ready = await self.set_show_params(await self.loaded_after_reboot(intact, files))
        outcome = await self.write_start_time(ready, start_gps_s)
        for drone, reason in outcome.failures.items():
            self.result.fail(drone, reason)
        self._note_boot_instants(outcome.ok)
        self.phase = "recheck"
        self.say(f"{len(outcome.ok)}/{len(drones)} rebooted drones rechecked and set again")
        return outcome.ok

    async def loaded_after_reboot(self, drones: list[DroneId], files: dict[DroneId, bytes]) -> list[DroneId]:
        """The rebooted ``drones`` that loaded their show file again: SHOW_CRC, as each reports it, is the file's."""
        await self.params.get_fleet(drones, P.SHOW_CRC)
        loaded = [d for d in drones if self.link.fleet[d].show_crc == mavftp_crc32(files[d])]
        for drone in set(drones) - set(loaded):
            self.result.fail(drone, f"show CRC {self.link.fleet[drone].show_crc:08x} after the reboot")
        return loaded

    async def _file_crc(self, drone: DroneId, path: str | None = None) -> int | None:
        """The drone's CalcFileCRC32 of ``path`` (default: its show file), or None when it cannot say."""
        path = path or self.show_file_path
        try:
            async with FtpClient(self.link, drone, self.options.upload.backoff) as ftp:
                return await ftp.crc32(path)
        except FtpError as exc:
            log.warning("[%s] drone %s: no CRC of %s: %s", self.phase, drone, path, exc)
            return None

    def _rebooted(self, drones: list[DroneId]) -> set[DroneId]:
        """The disarmed ``drones`` whose boot instant moved since their upload (they lost start time and arming)."""
        tolerance_s = self.options.preflight.reboot_tolerance_s
        out = set()
        for drone in drones:
            state, at_upload_s = self.link.fleet[drone], self.booted_at_upload_s.get(drone)
            booted_s = boot_instant_s(state)
            if not state.armed and None not in (booted_s, at_upload_s) and abs(booted_s - at_upload_s) > tolerance_s:
                out.add(drone)
        return out

    async def _rearm(self, drone: DroneId, mapping: SlotMapping, start_gps_s: float) -> None:
        """A drone that rebooted during the countdown: recheck it, set it again and arm it, if there is time."""
        phase = self.phase
        self.say(f"drone {drone} slot {mapping.slots[drone]} rebooted during the countdown: rechecking it")
        ready = await self.recheck_rebooted([drone], mapping, start_gps_s)
        self.phase = phase
        if not ready:
            return
        if start_gps_s - self.fleet_gps_now_s([drone]) < REARM_MARGIN_S:
            self.result.fail(drone, "rebooted during the countdown: no time left to arm it again")
            return
        outcome = await self.commands.command_fleet(ready, MavCmd.COMPONENT_ARM_DISARM, (1,))
        self.note_armed(outcome.accepted)
        for failed, reason in outcome.failures().items():
            self.result.fail(failed, reason)
        self.say(f"drone {drone}: {'armed again' if outcome.accepted else 'not armed again'}")

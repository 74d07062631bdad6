"""The landing bundles on the drones, a part of :class:`gcs.workflow.ShowWorkflow`.

With stored landings (gcs.landing_files) each drone gets, after its show file, its slot's bundle of every
stored landing (``fleet.landing_bundle``, at LANDING_BUNDLE_PATH). A stored landing commanded later sends
no file to a drone that holds its bundle (:attr:`LandingBundles.bundled`): only the activation
(gcs.landing). A drone whose bundle was not verified, or not rechecked since a reboot, and every drone of
a reattaching station until rechecked, gets its landing file when the landing is commanded.
"""

from __future__ import annotations

import asyncio

from fleet.mavlink.commands import LANDING_BUNDLE_PATH
from fleet.mavlink.ftp import mavftp_crc32
from fleet.state import DroneId
from gcs.landing import LandingShow
from gcs.mapping import SlotMapping
from gcs.upload import upload_fleet


class LandingBundles:
    """Writing and rechecking the drones' landing bundles."""

    bundled: set[DroneId]
    """The drones whose landing bundle was verified by CRC32 (at the upload, or rechecked since)."""

    def landing_bundles(self, mapping: SlotMapping, drones: list[DroneId]) -> dict[DroneId, bytes]:
        """Each of ``drones``' landing bundle (its show slot's, with several stations a slot of the whole show);
        none when the show has no stored landings or this firmware takes no landing file."""
        show = self.fleet_landing.show if self.fleet_landing is not None else LandingShow.of(self.assets)
        if show.stored is None or not self.plans_landing:
            return {}
        return {d: show.stored.bundle(show.first_slot + mapping.slots[d]) for d in drones}

    async def upload_bundles(self, mapping: SlotMapping, drones: list[DroneId]) -> None:
        """Write each of ``drones``' landing bundle; those verified by CRC32 hold it."""
        files = self.landing_bundles(mapping, drones)
        if not files:
            return
        await self._write_bundles(files)

    async def recheck_bundles(self, mapping: SlotMapping, drones: list[DroneId], rewrite: bool = True) -> None:
        """After a reboot or a reattach: each of ``drones``' CalcFileCRC32 of its bundle says whether it holds it;
        a differing one is written again if ``rewrite``."""
        files = self.landing_bundles(mapping, drones)
        if not files:
            return
        crcs = await asyncio.gather(*(self._file_crc(drone, LANDING_BUNDLE_PATH) for drone in files))
        held = {drone for (drone, data), crc in zip(files.items(), crcs) if crc == mavftp_crc32(data)}
        self.bundled = (self.bundled - set(files)) | held
        self.say(f"{len(held)}/{len(files)} drones hold their landing bundle")
        differing = {drone: data for drone, data in files.items() if drone not in held}
        if rewrite and differing:
            await self._write_bundles(differing)

    async def _write_bundles(self, files: dict[DroneId, bytes]) -> None:
        result = await upload_fleet(self.link, files, self.options.upload, path=LANDING_BUNDLE_PATH)
        self.bundled |= set(result.verified)
        for drone, reason in result.failures.items():
            self.say(f"drone {drone}: landing bundle not written ({reason}): a landing commanded sends it its file")
        self.say(f"{len(result.verified)} landing bundles ({sum(map(len, files.values())) // len(files)} bytes each) "
                 f"verified by CRC32 in {result.elapsed_s:.2f} s, {len(result.failures)} failed")

"""The station's FTP upload against MAVSDK's ftp_server, an independent MAVFTP implementation."""

from __future__ import annotations

import os

import pytest

from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from gcs.ftp import FtpClient
from gcs.upload import SHOW_FILE_PATH, UploadPolicy, upload_fleet

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Configuration, Mavsdk
from mavsdk.plugins.ftp_server import FtpServer


@pytest.fixture
def mavsdk_vehicles(tmp_path):
    """Start MAVSDK autopilots with an FTP server each; yields a function (link_port, n) -> root dirs."""
    started = []

    def start(link_port: int, n: int) -> list:
        roots = []
        for k in range(n):
            root = tmp_path / f"vehicle{k}"
            (root / "show").mkdir(parents=True)
            config = Configuration.create_manual(k + 1, 1, True)
            vehicle = Mavsdk(config)
            vehicle.add_any_connection(f"udpout://127.0.0.1:{link_port}")
            server = FtpServer(vehicle.server_component())
            server.set_root_dir(str(root))
            started.append((vehicle, server, config))
            roots.append(root)
        return roots

    yield start
    for vehicle, _, _ in started:
        vehicle.destroy()


async def test_pipelined_upload_to_mavsdk_is_byte_identical_with_agreeing_crc(mavsdk_vehicles):
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        roots = mavsdk_vehicles(link.local_address[1], 4)
        drones = await link.wait_for_drones(4, timeout_s=10.0)
        assert len(drones) == 4
        files = {drone: os.urandom(5000 + 1013 * k) for k, drone in enumerate(sorted(drones))}
        result = await upload_fleet(link, files, UploadPolicy(concurrency=4, window=6))
        assert result.failures == {}
        assert sorted(result.verified) == sorted(drones)
        for drone, data in files.items():
            stored = (roots[drone.sysid - 1] / "show" / "show.bin").read_bytes()
            assert stored == data
            async with FtpClient(link, drone) as ftp:
                assert await ftp.crc32(SHOW_FILE_PATH) == mavftp_crc32(data)


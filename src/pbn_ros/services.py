"""Services under the contract (`pbn_interfaces_py.topics.Service`): servers, clients, a blocking call.

Every service and client is created with the contract name *without* its leading "/" (relative),
so that it follows its node's namespace, as the topics do: `/pbn/safety/halt` of a node in
namespace `/rig1` is `/rig1/pbn/safety/halt`. The blocking `call` is for the command line (`pbn
halt|status|resume`), whose node is spun by nobody else; a node's own servers answer from its
executor.
"""

from __future__ import annotations

import importlib
import time

from pbn_interfaces_py.namespace import endpoint_name
from pbn_interfaces_py.topics import Service


def srv_class(service: Service):
    """The rclpy service class of a contract service ("std_srvs/srv/Trigger" -> std_srvs.srv.Trigger)."""
    pkg, kind, name = service.type.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def relative(service: Service) -> str:
    """The name a node creates the service with: the contract's, relative to the node's namespace."""
    return endpoint_name(service.name)


def create_service(node, service: Service, callback):
    """Serve `service` on `node`: callback(request, response) -> response, as rclpy's."""
    return node.create_service(srv_class(service), relative(service), callback)


def create_client(node, service: Service):
    """A client of `service` from `node` (its namespace applies)."""
    return node.create_client(srv_class(service), relative(service))


def wait_ready(node, client, deadline: float) -> bool:
    """Spin `node` until a server of the client's service is matched, or until `deadline`
    (time.monotonic); whether one is."""
    import rclpy

    while not client.service_is_ready():
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def call(node, client, deadline: float, request=None):
    """Send one request (an empty one by default: std_srvs/Trigger) and spin `node` until its
    response or `deadline` (time.monotonic); the response, or None when none came in time (the
    pending request is then forgotten, so a late response is dropped)."""
    import rclpy

    future = client.call_async(request if request is not None else client.srv_type.Request())
    while not future.done():
        left = deadline - time.monotonic()
        if left <= 0:
            client.remove_pending_request(future)
            return None
        rclpy.spin_once(node, timeout_sec=min(0.05, left))
    return future.result()

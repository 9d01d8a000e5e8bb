"""dynamic_reconfigure both ways: a server description from a parameter space, and a client
that sends a whole set in one service call with a timeout.

dynamic_reconfigure normally generates a ``<Name>Config`` Python module from a ``.cfg`` file
at build time (catkin). The server only reads a few module attributes from it
(``config_description``, ``min``, ``max``, ``defaults``, ``level``, ``type``, ``all_level``;
see ``dynamic_reconfigure/server.py`` and ``encoding.py``), so :func:`config_type` builds the
same attributes from the parameter space at run time, the way the generated modules lay them
out: one top-level group ``Default`` holding one ``double`` parameter per tunable, with the
declared range, default and description.

Import this module only after :func:`policyllm.bridge.rosenv.import_ros`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import rospy
from dynamic_reconfigure.encoding import encode_config, extract_params
from dynamic_reconfigure.msg import Config
from dynamic_reconfigure.srv import Reconfigure

from ..spec import ParameterSpace, RosSettings
from .tuning import ControllerError

__all__ = ["config_type", "ReconfigureLink", "config_values"]


def config_type(space: ParameterSpace, settings: RosSettings) -> SimpleNamespace:
    """A stand-in for a generated ``<Name>Config`` module: the space's tunables as doubles,
    under the controller's names (``ros.parameters``)."""
    params = []
    for ours, spec in space.parameters.items():
        params.append({
            "name": settings.their_name(ours), "type": "double", "default": float(spec.default),
            "level": 1, "description": f"{spec.description} [{spec.unit}]",
            "min": float(spec.min), "max": float(spec.max), "srcline": 0,
            "srcfile": "policyllm/bridge/reconfigure.py", "edit_method": "", "ctype": "double",
            "cconsttype": "const double",
        })
    description = {"name": "Default", "type": "", "state": True, "cstate": "true", "id": 0,
                   "parent": 0, "parameters": params, "groups": [], "srcline": 0,
                   "srcfile": "policyllm/bridge/reconfigure.py", "class": "DEFAULT",
                   "parentclass": "", "parentname": "Default", "field": "default",
                   "upper": "DEFAULT", "lower": "groups"}
    flat = extract_params(description)
    return SimpleNamespace(
        config_description=description,
        min={p["name"]: p["min"] for p in flat},
        max={p["name"]: p["max"] for p in flat},
        defaults={p["name"]: p["default"] for p in flat},
        level={p["name"]: p["level"] for p in flat},
        type={p["name"]: p["type"] for p in flat},
        all_level=1,
    )


def config_values(msg: Config) -> dict[str, float]:
    """The doubles of a ``dynamic_reconfigure/Config`` message."""
    return {d.name: float(d.value) for d in msg.doubles}


class ReconfigureLink:
    """Sends whole sets to a dynamic_reconfigure server (``/NAME/set_parameters``).

    One set is one ``Reconfigure`` service call carrying every parameter, so the server's
    callback sees it whole. The call runs on a helper thread so that it can time out; a call
    that fails, times out or comes back with other values raises :class:`ControllerError`.
    """

    def __init__(self, server: str) -> None:
        self.server = server.rstrip("/")
        self.service = f"{self.server}/set_parameters"
        self._proxy: rospy.ServiceProxy | None = None
        self.last_reply: dict[str, float] | None = None

    def present(self, timeout_s: float = 0.5) -> bool:
        """Whether the server's service is registered with the master right now."""
        try:
            rospy.wait_for_service(self.service, timeout=timeout_s)
        except (rospy.ROSException, rospy.ROSInterruptException, OSError):
            return False
        return True

    def apply(self, values: Mapping[str, float], timeout_s: float) -> None:
        for name, value in values.items():
            if not math.isfinite(value):
                raise ControllerError(f"refusing to send non-finite {name}={value}")
        request = encode_config(dict(values))
        outcome: dict[str, Any] = {}

        def call() -> None:
            try:
                if self._proxy is None:
                    self._proxy = rospy.ServiceProxy(self.service, Reconfigure)
                outcome["reply"] = self._proxy(request)
            except Exception as exc:  # noqa: BLE001 - handed to the caller below
                self._proxy = None
                outcome["error"] = exc

        worker = threading.Thread(target=call, name="policyllm-reconfigure", daemon=True)
        worker.start()
        worker.join(timeout_s)
        if worker.is_alive():
            raise ControllerError(f"{self.service} did not answer within {timeout_s:g} s")
        if "error" in outcome:
            exc = outcome["error"]
            raise ControllerError(f"{self.service} failed: {type(exc).__name__}: {exc}")
        reply = config_values(outcome["reply"].config)
        self.last_reply = reply
        off = {k: (v, reply.get(k)) for k, v in values.items()
               if reply.get(k) is None or abs(reply[k] - v) > 1e-9 * max(1.0, abs(v))}
        if off:
            raise ControllerError(f"{self.service} answered with other values: "
                                  + ", ".join(f"{k} sent {a:g} got {b}" for k, (a, b)
                                              in off.items()))

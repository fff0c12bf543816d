"""``/clinic``: what the dashboard needs to know of the clinic itself.

``GET /clinic`` answers ``{"time_zone": "Europe/Paris"}`` (``EXOREHAB_CLINIC_TZ``, an
IANA name): the API speaks ISO-8601 UTC everywhere, and the browser shows every date
and time in this zone, whatever the computer it runs on is set to.
"""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from ..security import CurrentUser, SettingsDep

router = APIRouter(prefix="/clinic", tags=["clinic"])


class Clinic(BaseModel):
    time_zone: str  # IANA name: the dates of the dashboard and of the progress report


@router.get("")
def clinic(_user: CurrentUser, settings: SettingsDep) -> Clinic:
    return Clinic(time_zone=settings.clinic_tz)

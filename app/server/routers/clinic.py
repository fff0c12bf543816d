"""``/clinic``: what the dashboard needs to know of the clinic itself.

``GET /clinic`` answers ``{"time_zone": "Europe/Paris", "language": "fr", "languages":
["en", "fr"]}``:

- ``time_zone`` (``EXOREHAB_CLINIC_TZ``, an IANA name): the API speaks ISO-8601 UTC
  everywhere, and the browser shows every date and time in this zone, whatever the
  computer it runs on is set to;
- ``language`` (``EXOREHAB_CLINIC_LANGUAGE``): the dashboard's language for an account
  that has not chosen one (``PATCH /users/me``); ``languages``: those it can choose.
"""

from __future__ import annotations

from typing import get_args

from fastapi import APIRouter
from pydantic import BaseModel

from ..schemas import Language
from ..security import CurrentUser, SettingsDep

router = APIRouter(prefix="/clinic", tags=["clinic"])


class Clinic(BaseModel):
    time_zone: str  # IANA name: the dates of the dashboard and of the progress report
    language: Language  # the default of accounts that have not chosen
    languages: list[Language]


@router.get("")
def clinic(_user: CurrentUser, settings: SettingsDep) -> Clinic:
    return Clinic(
        time_zone=settings.clinic_tz,
        language=settings.clinic_language,
        languages=list(get_args(Language)),
    )

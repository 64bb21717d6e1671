"""The plug-in's translations: gettext, domain ``vitrail-stained-glass``.

GIMP 3 asks each plug-in for its gettext domain and catalogue folder
(``Gimp.PlugIn.do_set_i18n``); the plug-in answers with :func:`set_i18n` and translates its
own strings with :func:`_`.  Strings that must be marked where they are declared but
translated later (the argument tables) use :func:`N_`.  Only English ships: with no
``locale/<lang>/LC_MESSAGES/vitrail-stained-glass.mo`` in the plug-in folder, ``_`` gives
the English text back.  Python's own :mod:`gettext` reads the catalogue, so the same
strings translate whether the engine runs in GIMP's Python or not, in the language GIMP
was started in (``LANGUAGE``, ``LC_ALL``, ``LC_MESSAGES``, ``LANG``).

The bundle's ``locale/vitrail-stained-glass.pot`` (written by packaging/gimp/build.py) is
the template a translator starts from (``msginit``, then ``msgfmt`` into
``locale/<lang>/LC_MESSAGES/``): every ``_`` and ``N_`` string of the plug-in's files, and
the parameter labels and help of the engine's schema, which pass through ``_`` when GIMP's
arguments are declared (the schema itself has no gettext marks: the engine knows nothing
of its hosts).
"""

from __future__ import annotations

import gettext
import os

__all__ = ["DOMAIN", "LOCALE_DIR", "N_", "_", "set_i18n", "translation"]

DOMAIN = "vitrail-stained-glass"
#: ``locale/`` in the plug-in folder, where GIMP looks by default too.
LOCALE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "locale")

_translation: gettext.NullTranslations | None = None


def translation(localedir: str | None = None, languages=None) -> gettext.NullTranslations:
    """The catalogue for the user's language, or English (the strings as written)."""
    return gettext.translation(DOMAIN, localedir or LOCALE_DIR, languages=languages, fallback=True)


def _(message: str) -> str:
    """``message`` in the user's language (English where no catalogue has it)."""
    global _translation
    if _translation is None:
        _translation = translation()
    return _translation.gettext(message)


def N_(message: str) -> str:
    """Mark ``message`` for translation without translating it yet (tables of strings)."""
    return message


def set_i18n():
    """What ``Gimp.PlugIn.do_set_i18n`` returns: translations on, with this domain and the
    plug-in's ``locale/`` folder (GIMP wants it relative to the plug-in folder, and
    existing; the bundle ships it with the template ``vitrail-stained-glass.pot``).  From
    a folder without it (a checkout), translations are off, as GIMP would warn otherwise."""
    if not os.path.isdir(LOCALE_DIR):
        return False
    return True, DOMAIN, os.path.basename(LOCALE_DIR)

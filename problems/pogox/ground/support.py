"""The support of the ground models in the ground-phase length: the contacts the data hold."""

from __future__ import annotations

import numpy as np

from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.types import PogoXError

#: Contacts of the data that must last at least ``N2`` samples for ``N2`` to
#: count as supported (:func:`contact_support`).
MIN_SUPPORTING_CONTACTS = 5


def contact_support(dataset: PogoXDataset, min_contacts: int = MIN_SUPPORTING_CONTACTS) -> int:
    """The longest ground phase (samples) that at least ``min_contacts`` contacts of the data last.

    This is the *support* of both ground models in ``N2``: a ground phase
    longer than the data's contacts asks the data transition matrix for
    forces at horizon steps that no data window with a contact that long
    ever showed (and the static fit was never checked against one). A length
    that only one or two contacts reach is supported no better: on mattress
    data collected at a 0.1 ms MuJoCo step (contacts of 29, 30 and, twice, 31
    samples) DAMP chose ``N2 = 31`` and planned a liftoff 5 ms later than any
    the robot then made, which cost both MPCs 10 mm in every flight.

    Raises
    ------
    PogoXError
        If fewer than ``min_contacts`` contacts are in the dataset.
    """
    return samples_support(dataset.samples["contact"], min_contacts)


def samples_support(contact: np.ndarray, min_contacts: int = MIN_SUPPORTING_CONTACTS) -> int:
    """:func:`contact_support` of the contact flags ``contact``, shape ``(T,)`` (0/1).

    Raises
    ------
    PogoXError
        If fewer than ``min_contacts`` contacts are in the samples.
    """
    flags = np.r_[0, np.asarray(contact).astype(bool).astype(int), 0]
    edges = np.flatnonzero(np.diff(flags))
    lengths = np.sort(edges[1::2] - edges[::2])[::-1]
    if lengths.size < min_contacts:
        raise PogoXError(
            f"the samples hold {lengths.size} contacts; the ground models need at least "
            f"{min_contacts} to support a ground phase"
        )
    return int(lengths[min_contacts - 1])

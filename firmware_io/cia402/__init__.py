"""CiA 402 (CANopen drive profile) drives: the host client on the ``canopen``
library (:mod:`.client`, :mod:`.network`), the object dictionary files and
checks (:mod:`.od`), the profile's words and codes (:mod:`.codec`)."""

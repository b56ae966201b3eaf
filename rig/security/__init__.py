"""Security of the link at the rig end (DESIGN §4): key material for test and lab setups
(``hil keys``) and the gateway's log of what the link's security refused. The settings every
process needs (TLS, authentication, the ACL in its Zenoh configuration) are protocol.security's.

May import protocol.
"""

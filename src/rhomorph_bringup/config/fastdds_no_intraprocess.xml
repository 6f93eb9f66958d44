<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS library settings for the workspace (scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless it is set already): intra-process delivery OFF, so endpoints in one process talk
  through the same shared-memory / UDP transports as endpoints in different processes.

  Why: with the default (FULL), Fast DDS 2.14 delivers discovery data in the thread that
  creates or destroys an endpoint, taking the locks of the receiving participant in the
  wrong order (endpoint, then PDP; see eProsima/Fast-DDS#1016, #6193, #5034). On this
  workspace's loaded test machines that showed as a pytest process deadlocked destroying a
  client (EDPSimple::removeLocalReader -> intra-process delivery -> PDP::removeReaderProxyData,
  the GIL held) and as nodes hanging in destroy_participant at Ctrl-C.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <library_settings>
        <intraprocess_delivery>OFF</intraprocess_delivery>
    </library_settings>
</dds>

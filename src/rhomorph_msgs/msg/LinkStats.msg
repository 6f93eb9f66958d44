# Radio link statistics of one module, counted by the gateway since it started.
uint32 sent          # payloads sent to the module (first transmissions)
uint32 acked         # payloads acknowledged by the module
uint32 retries       # retransmissions (auto-ack retries plus link-level resends)
uint32 lost          # payloads given up on after the last retry
uint32 duplicates    # received payloads dropped as duplicates (same sequence number)
uint32 corrupt       # serial frames dropped by the PC for a bad CRC or framing
float32 quality      # acked / (sent + retries), 0..1; NaN before the first send

<?xml version="1.0"?>
<!--
  lawn_swipt.xml: the MAVLink 2 dialect of the lawn-swipt SITL bridge ("LAWNs Meet SWIPT").

  It includes common.xml (which includes standard.xml and minimal.xml) and adds this
  project's messages. Python code is generated from it by pymavlink's mavgen at first
  use (protocol.mavlink.dialect); nothing here is hand-encoded.

  Message id range: 61500 - 61599 (private to this project).
    common.xml uses ids up to 12920, ardupilotmega.xml 150 - 11060, and the other dialects
    shipped with pymavlink use 8000 - 8999 (ASLUAV), 10001 - 10999 (uAvionix),
    10150 - 10199 (loweheiser), 17000 - 17158 (test dialects), 42000 - 42999 (icarous),
    50000 - 50099 (cubepilot), 52000 - 52099 (csAirLink), 60000 - 60099 (storm32, AVSSUAS).
    all.xml reserves "52100 - ? < 60000" for the next official allocations, so a range
    above 60099 stays clear of future upstream dialects. tests/test_mavlink_dialect.py
    checks every XML shipped inside the installed pymavlink against this range.

  Frames: the paper's plane (x east, y north), so u1 is the east and u2 the north
  acceleration (NOTES.md section 7); powers in W, energies in J, SINR linear (not dB).

  LAWN_TX_CONFIG and LAWN_TX_BEAM are the channel emulator's SIDE CHANNEL, not something a
  real base station would send: the simulated air interface of each vehicle needs what the
  BS radiated in a slot (the information beams w_k and the energy covariance V) to compute
  the received powers |w_k^H h|^2 and h^H V h for its true channel h. They travel from the
  GCS to every vehicle outside the modelled (lossy) radio link.
-->
<mavlink>
  <include>common.xml</include>
  <dialect>61</dialect>
  <enums>
    <enum name="LAWN_LINK_FLAGS" bitmask="true">
      <description>Flags of a LAWN_LINK_REPORT.</description>
      <entry value="1" name="LAWN_LINK_FLAGS_DECODED">
        <description>The slot's command block was decoded (no block error drawn).</description>
      </entry>
      <entry value="2" name="LAWN_LINK_FLAGS_HOLDING">
        <description>The vehicle is applying an older command (decode failure policy "hold").</description>
      </entry>
      <entry value="4" name="LAWN_LINK_FLAGS_TX_CONFIG_MISSING">
        <description>The side-channel transmit configuration of the slot was incomplete.</description>
      </entry>
    </enum>
    <enum name="LAWN_END_REASON">
      <description>Why the GCS ended a run (LAWN_END_OF_RUN.reason).</description>
      <entry value="1" name="LAWN_END_REASON_ALL_ARRIVED">
        <description>Every UAS arrived (or every one not arrived was lost).</description>
      </entry>
      <entry value="2" name="LAWN_END_REASON_DURATION">
        <description>The run's duration was reached.</description>
      </entry>
      <entry value="3" name="LAWN_END_REASON_STOPPED">
        <description>The GCS was stopped (a signal, its launcher gone, or an error).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="61500" name="LAWN_SLOT_COMMAND">
      <description>The BS's per-slot command to one UAS: planar acceleration from the MPC, the power-splitting ratio, and the finite-blocklength code of the block that carries this frame. It is the payload of the modelled radio link (D bits in l channel uses).</description>
      <field type="uint8_t" name="target_system">System ID of the UAS.</field>
      <field type="uint8_t" name="target_component">Component ID (MAV_COMP_ID_AUTOPILOT1 = 1; never 0, so the payload is never zero-truncated).</field>
      <field type="uint32_t" name="slot">Slot index n (the command applies during [n dt, (n + 1) dt)).</field>
      <field type="uint64_t" name="time_usec" units="us">Simulation time at the start of the slot.</field>
      <field type="float" name="u1" units="m/s/s">Commanded acceleration along the paper's x axis (east).</field>
      <field type="float" name="u2" units="m/s/s">Commanded acceleration along the paper's y axis (north).</field>
      <field type="float" name="alpha">Power-splitting ratio: fraction of received power sent to information decoding, in (0, 1].</field>
      <field type="float" name="rate" units="bits/use">Coding rate R of the block, bits per channel use.</field>
      <field type="float" name="target_eps">Target block error probability the rate was chosen for.</field>
      <field type="uint16_t" name="blocklength">Blocklength l of the block, channel uses.</field>
    </message>
    <message id="61501" name="LAWN_TX_CONFIG">
      <description>Side channel of the channel emulator (not a real BS message): header of the slot's transmit configuration. It is followed by ceil((n_uas + n_energy_beams) * n_antennas / 30) LAWN_TX_BEAM chunks of the same slot (in one datagram with the slot command, or split over several datagrams when they do not fit one).</description>
      <field type="uint32_t" name="slot">Slot index.</field>
      <field type="uint64_t" name="time_usec" units="us">Simulation time at the start of the slot.</field>
      <field type="float" name="total_power_w" units="W">Total transmit power tr(sum_k W_k + V).</field>
      <field type="uint8_t" name="n_uas">Number K of information beams (UAS), at most 64.</field>
      <field type="uint8_t" name="n_antennas">Number Nt of BS antennas, at most 64.</field>
      <field type="uint8_t" name="n_energy_beams">Number of energy beams (rank of V), at most n_antennas.</field>
      <field type="uint8_t[16]" name="uas_sysid">MAVLink system id of the UAS served by information beam k, k &lt; 16 (0 for k >= n_uas).</field>
      <extensions/>
      <field type="uint8_t[48]" name="uas_sysid_ext">MAVLink system id of the UAS served by information beam 16 + i (0 for 16 + i >= n_uas). An extension: all zero for K &lt;= 16, so MAVLink 2 trims it and those frames are as before.</field>
    </message>
    <message id="61502" name="LAWN_TX_BEAM">
      <description>Side channel of the channel emulator: up to 30 consecutive complex entries of the slot's stacked beam matrix [w_1; ..; w_K; e_1; ..; e_J] (one row of n_antennas entries per beam, rows concatenated), starting at entry start. Every chunk but the last carries 30 entries.</description>
      <field type="uint32_t" name="slot">Slot index.</field>
      <field type="uint32_t" name="start">Index of the first entry in the stacked beam matrix (beam start / n_antennas, antenna start % n_antennas); a multiple of 30.</field>
      <field type="float[30]" name="re" units="W^0.5">Real parts of the entries start .. start + count - 1.</field>
      <field type="float[30]" name="im" units="W^0.5">Imaginary parts of the same entries.</field>
      <field type="uint8_t" name="count">Number of valid entries, 1 .. 30.</field>
    </message>
    <message id="61503" name="LAWN_LINK_REPORT">
      <description>The UAS's per-slot link and energy report: what its receiver drew for the slot's command block and what it harvested.</description>
      <field type="uint32_t" name="slot">Slot index the report is for.</field>
      <field type="uint64_t" name="time_usec" units="us">Simulation time at the start of the slot.</field>
      <field type="uint32_t" name="command_slot">Slot index of the command being applied (older than slot when holding).</field>
      <field type="float" name="sinr">True SINR of the information branch, linear.</field>
      <field type="float" name="eps">Block error probability at the true SINR for the block's rate and blocklength.</field>
      <field type="float" name="harvested_power_w" units="W">Power harvested in the slot.</field>
      <field type="float" name="harvested_energy_j" units="J">Energy harvested since the start of the run.</field>
      <field type="float" name="battery_energy_j" units="J">Battery energy remaining.</field>
      <field type="float" name="battery_soc">Battery state of charge, 0 .. 1.</field>
      <field type="uint8_t" name="flags" enum="LAWN_LINK_FLAGS" display="bitmask">LAWN_LINK_FLAGS bits.</field>
    </message>
    <message id="61504" name="LAWN_END_OF_RUN">
      <description>The GCS ended the run: the UAS lands and disarms where it is, sends its last telemetry and LAWN_END_OF_RUN_ACK, finishes its log and ends. Sent signed, repeated until acknowledged or a bound.</description>
      <field type="uint8_t" name="target_system">System ID of the UAS.</field>
      <field type="uint8_t" name="target_component">Component ID (MAV_COMP_ID_AUTOPILOT1 = 1).</field>
      <field type="uint32_t" name="slot">The first slot the GCS did not command (the run's number of slots).</field>
      <field type="uint8_t" name="reason" enum="LAWN_END_REASON">Why the run ended.</field>
    </message>
    <message id="61505" name="LAWN_END_OF_RUN_ACK">
      <description>The UAS's answer to LAWN_END_OF_RUN: it has landed and disarmed.</description>
      <field type="uint32_t" name="slot">The slot the UAS's flight ended at (its next, never flown, slot).</field>
      <field type="uint8_t" name="reason" enum="LAWN_END_REASON">The reason it was given.</field>
    </message>
  </messages>
</mavlink>

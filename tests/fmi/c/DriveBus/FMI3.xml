<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="DriveBus"
  description="Drive ECU (P on the speed error) as an FMI-LS-BUS CAN Network FMU: tests of beips-hil"
  generationTool="hand-written" instantiationToken="{9d1f0a52-6a43-4c8e-a7f5-2b6f0e3c4d11}">
  <CoSimulation modelIdentifier="DriveBus" canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="0.01"
    hasEventMode="true"/>
  <DefaultExperiment startTime="0" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Binary name="CAN.Rx_Data" valueReference="1" causality="input" variability="discrete" clocks="2"
      mimeType="application/org.fmi-standard.fmi-ls-bus.can; version=&quot;1.0.0&quot;"><Start value=""/></Binary>
    <Clock name="CAN.Rx_Clock" valueReference="2" causality="input" variability="discrete" intervalVariability="triggered"/>
    <Binary name="CAN.Tx_Data" valueReference="3" causality="output" variability="discrete" clocks="4"
      mimeType="application/org.fmi-standard.fmi-ls-bus.can; version=&quot;1.0.0&quot;"/>
    <Clock name="CAN.Tx_Clock" valueReference="4" causality="input" variability="discrete" intervalVariability="constant"
      intervalDecimal="0.01"/>
    <Boolean name="CAN.BusNotifications" valueReference="5" causality="parameter" variability="fixed" start="false"/>
    <Float64 name="kp" valueReference="6" causality="parameter" variability="fixed" start="2.0" description="A/rpm"/>
    <Float64 name="i_max" valueReference="7" causality="parameter" variability="fixed" start="1200" description="A"/>
    <Int32 name="tec" valueReference="8" causality="output" variability="discrete" description="transmit error counter"/>
    <Int32 name="rec" valueReference="9" causality="output" variability="discrete" description="receive error counter"/>
    <Int32 name="node_state" valueReference="10" causality="output" variability="discrete" description="1 error-active, 2 error-passive, 3 bus-off"/>
    <UInt32 name="n_rx" valueReference="11" causality="output" variability="discrete"/>
    <UInt32 name="n_confirm" valueReference="12" causality="output" variability="discrete"/>
    <UInt32 name="n_bus_error" valueReference="13" causality="output" variability="discrete"/>
    <UInt32 name="n_tx" valueReference="14" causality="output" variability="discrete"/>
    <UInt32 name="n_crc_bad" valueReference="15" causality="output" variability="discrete"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/><Output valueReference="8"/><Output valueReference="9"/><Output valueReference="10"/>
    <Output valueReference="11"/><Output valueReference="12"/><Output valueReference="13"/><Output valueReference="14"/>
    <Output valueReference="15"/>
  </ModelStructure>
</fmiModelDescription>

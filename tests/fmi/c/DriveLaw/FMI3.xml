<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="DriveLaw"
  description="Drive speed law (P on the speed error) with a variable of every FMI 3.0 type: tests of beips-hil"
  generationTool="hand-written" instantiationToken="{5b6c3c0e-2f0e-4f55-9f3c-0d7e11a1d0a1}">
  <CoSimulation modelIdentifier="DriveLaw" canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="0.005"/>
  <UnitDefinitions>
    <Unit name="rpm"><BaseUnit s="-1" rad="1" factor="0.10471975511965977"/></Unit>
    <Unit name="rad/s"><BaseUnit s="-1" rad="1"/></Unit>
    <Unit name="kV"><BaseUnit kg="1" m="2" s="-3" A="-1" factor="1000"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="kA"><BaseUnit A="1" factor="1000"/></Unit>
    <Unit name="A/rpm"><BaseUnit A="1" s="1" rad="-1" factor="9.549296585513721"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="DriveMode">
      <Item name="STANDBY" value="1"/>
      <Item name="CURRENT" value="2"/>
    </EnumerationType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Int16 name="speed_ref" valueReference="1" causality="input" variability="discrete" start="0" description="speed set-point"/>
    <Float32 name="speed" valueReference="2" causality="input" unit="rad/s" start="0" description="motor speed"/>
    <Float64 name="v_dc" valueReference="3" causality="input" unit="kV" start="0" description="DC bus voltage"/>
    <Int32 name="torque" valueReference="4" causality="input" variability="discrete" start="0" description="motor torque (echoed)"/>
    <Boolean name="enable_req" valueReference="5" causality="input" variability="discrete" start="false"/>
    <Enumeration name="mode_req" valueReference="6" declaredType="DriveMode" causality="input" variability="discrete" start="1"/>
    <UInt64 name="spare" valueReference="7" causality="input" variability="discrete" start="7" description="fed by nobody"/>
    <String name="tag" valueReference="8" causality="input" variability="discrete"><Start value="none"/></String>
    <Binary name="blob" valueReference="9" causality="input" variability="discrete"><Start value=""/></Binary>
    <Float64 name="gains" valueReference="10" causality="parameter" variability="fixed" start="2.0 0.0" description="[kp A/rpm, id A]">
      <Dimension start="2"/>
    </Float64>
    <Float32 name="i_max" valueReference="11" causality="parameter" variability="fixed" unit="A" start="1500"/>
    <Float32 name="id_ref" valueReference="12" causality="output" unit="A"/>
    <Float64 name="iq_ref" valueReference="13" causality="output" unit="kA"/>
    <Boolean name="enable" valueReference="14" causality="output" variability="discrete"/>
    <Enumeration name="mode" valueReference="15" declaredType="DriveMode" causality="output" variability="discrete"/>
    <UInt32 name="steps" valueReference="16" causality="output" variability="discrete"/>
    <Int64 name="t_ms" valueReference="17" causality="output" variability="discrete"/>
    <Int8 name="err_sign" valueReference="18" causality="output" variability="discrete"/>
    <UInt16 name="vdc_volts" valueReference="19" causality="output" variability="discrete"/>
    <UInt8 name="tag_len" valueReference="20" causality="output" variability="discrete"/>
    <UInt64 name="blob_len" valueReference="21" causality="output" variability="discrete"/>
    <Int16 name="echo" valueReference="22" causality="output" variability="discrete"/>
    <String name="tag_out" valueReference="23" causality="output" variability="discrete"/>
    <Binary name="blob_out" valueReference="24" causality="output" variability="discrete"/>
    <Int32 name="torque_out" valueReference="25" causality="output" variability="discrete"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="12"/><Output valueReference="13"/><Output valueReference="14"/><Output valueReference="15"/>
    <Output valueReference="16"/><Output valueReference="17"/><Output valueReference="18"/><Output valueReference="19"/>
    <Output valueReference="20"/><Output valueReference="21"/><Output valueReference="22"/><Output valueReference="23"/>
    <Output valueReference="24"/><Output valueReference="25"/>
  </ModelStructure>
</fmiModelDescription>

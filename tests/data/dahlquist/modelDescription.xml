<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Dahlquist" guid="{6c2f1a7e-3b7d-4c1e-9f3a-5d2b8e0c4a11}"
  description="dx/dt = -k x + u, explicit Euler; a C FMU for the pipe-cosim check tests" author="pipe-cosim tests"
  version="1.0" generationTool="hand-written" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Dahlquist" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.05"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="1"/>
    </ScalarVariable>
    <ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed" initial="exact">
      <Real start="1"/>
    </ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous">
      <Real start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>

<?xml version="1.0" encoding="UTF-8" ?>
<!-- sph2vdb wave case: a piston wave maker sends regular waves along a narrow 3-D flume;
     a floating box rides them and they break on a sloping beach at the far end.
     Units: metres, seconds, kg/m^3. Still water depth 0.16 m, waves H = 0.05 m, T = 0.8 s. -->
<case>
    <casedef>
        <constantsdef>
            <gravity x="0" y="0" z="-9.81" units_comment="m/s^2" />
            <rhop0 value="1000" units_comment="kg/m^3" />
            <rhopgradient value="2" comment="hydrostatic initial density (water column)" />
            <hswl value="0" auto="true" units_comment="metres (m)" />
            <gamma value="7" />
            <speedsystem value="0" auto="true" />
            <coefsound value="20" />
            <speedsound value="0" auto="true" />
            <coefh value="1.0" comment="h = coefh * sqrt(3 * dp^2)" />
            <cflnumber value="0.2" />
        </constantsdef>
        <mkconfig boundcount="240" fluidcount="9" />
        <geometry>
            <definition dp="0.02" units_comment="metres (m)">
                <pointmin x="-0.15" y="-0.05" z="-0.05" />
                <pointmax x="1.9" y="0.34" z="0.6" />
            </definition>
            <commands>
                <mainlist>
                    <setshapemode>dp | bound</setshapemode>
                    <setdrawmode mode="full" />
                    <!-- still water between the piston and the far wall -->
                    <setmkfluid mk="0" />
                    <drawbox>
                        <boxfill>solid</boxfill>
                        <point x="0" y="0" z="0" />
                        <size x="1.8" y="0.24" z="0.16" />
                    </drawbox>
                    <!-- flume: floor, side walls and both end walls (open top) -->
                    <setmkbound mk="0" />
                    <drawbox>
                        <boxfill>bottom | left | right | front | back</boxfill>
                        <point x="-0.1" y="0" z="0" />
                        <size x="1.9" y="0.24" z="0.36" />
                    </drawbox>
                    <shapeout file="Flume" />
                    <!-- beach: remove the water under the slope, then draw the slope's faces -->
                    <setmkvoid />
                    <setdrawmode mode="solid" />
                    <drawprism>
                        <point x="1.1" y="0" z="0" />
                        <point x="1.8" y="0" z="0.3" />
                        <point x="1.8" y="0" z="0" />
                        <point x="1.1" y="0.24" z="0" />
                        <point x="1.8" y="0.24" z="0.3" />
                        <point x="1.8" y="0.24" z="0" />
                    </drawprism>
                    <setmkbound mk="1" />
                    <setdrawmode mode="face" />
                    <drawprism>
                        <point x="1.1" y="0" z="0" />
                        <point x="1.8" y="0" z="0" />
                        <point x="1.8" y="0" z="0.3" />
                        <point x="1.1" y="0.24" z="0" />
                        <point x="1.8" y="0.24" z="0" />
                        <point x="1.8" y="0.24" z="0.3" />
                    </drawprism>
                    <setdrawmode mode="full" />
                    <shapeout file="Beach" />
                    <!-- piston wave maker: two particle layers just behind the water -->
                    <setmkbound mk="10" />
                    <drawbox>
                        <boxfill>solid</boxfill>
                        <point x="-0.02" y="0.02" z="0.02" />
                        <size x="0.02" y="0.2" z="0.3" />
                    </drawbox>
                    <shapeout file="Piston" />
                    <!-- floating box, density 500 kg/m^3: it floats half immersed -->
                    <setmkbound mk="50" />
                    <drawbox>
                        <boxfill>solid</boxfill>
                        <point x="0.55" y="0.06" z="0.12" />
                        <size x="0.12" y="0.12" z="0.08" />
                    </drawbox>
                    <shapeout file="FloatingBox" />
                </mainlist>
            </commands>
        </geometry>
        <floatings>
            <floating mkbound="50" relativeweight="0.5" />
        </floatings>
        <motion>
            <objreal ref="10">
                <begin mov="1" start="0" />
                <mvnull id="1" />
            </objreal>
        </motion>
    </casedef>
    <execution>
        <special>
            <wavepaddles>
                <piston>
                    <mkbound value="10" />
                    <start value="0" />
                    <duration value="0" comment="until the end of the run" />
                    <depth value="0.16" />
                    <pistondir x="1" y="0" z="0" />
                    <waveorder value="1" />
                    <waveheight value="0.05" />
                    <waveperiod value="0.8" />
                    <gainstroke value="1" />
                    <phase value="0" />
                    <ramp value="1" comment="one period of ramp-up" />
                </piston>
            </wavepaddles>
        </special>
        <parameters>
            <parameter key="SavePosDouble" value="0" />
            <parameter key="StepAlgorithm" value="1" comment="1:Verlet" />
            <parameter key="VerletSteps" value="40" />
            <parameter key="Kernel" value="2" comment="2:Wendland" />
            <parameter key="ViscoTreatment" value="1" comment="1:Artificial" />
            <parameter key="Visco" value="0.01" />
            <parameter key="ViscoBoundFactor" value="1" />
            <parameter key="DensityDT" value="2" comment="Fourtakas" />
            <parameter key="DensityDTvalue" value="0.1" />
            <parameter key="Shifting" value="0" />
            <parameter key="RigidAlgorithm" value="1" comment="1:SPH" />
            <parameter key="FtPause" value="0.0" />
            <parameter key="CoefDtMin" value="0.05" />
            <parameter key="DtIni" value="0" />
            <parameter key="DtMin" value="0" />
            <parameter key="DtAllParticles" value="0" />
            <parameter key="TimeMax" value="2.0" units_comment="seconds" />
            <parameter key="TimeOut" value="0.04" units_comment="seconds" />
            <parameter key="PartsOutMax" value="1" />
            <parameter key="RhopOutMin" value="700" />
            <parameter key="RhopOutMax" value="1300" />
            <simulationdomain>
                <posmin x="default" y="default" z="default" />
                <posmax x="default" y="default" z="default + 50%" />
            </simulationdomain>
        </parameters>
    </execution>
</case>

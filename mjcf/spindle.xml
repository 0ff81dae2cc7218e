<mujoco model="amb_spindle">
  <compiler angle="radian" autolimits="true"/>
  <size nuserdata="32"/>
  <option timestep="0.0002" integrator="RK4" gravity="0 -9.81 0">
    <flag contact="disable"/>
  </option>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.65 1"/>
    <general dyntype="integrator" gainprm="0" biastype="none" gear="0 0 0 0 0 0"/>
  </default>
  <worldbody>
    <body name="stator">
      <geom name="amb1_stator" type="cylinder" pos="0 0 -0.245" size="0.05075 0.02" rgba="0.3 0.35 0.5 0.25" group="2"/>
      <geom name="amb2_stator" type="cylinder" pos="0 0 0.245" size="0.05075 0.02" rgba="0.3 0.35 0.5 0.25" group="2"/>
      <geom name="motor_stator" type="cylinder" pos="0 0 0.06" size="0.04575 0.02" rgba="0.3 0.35 0.5 0.25" group="2"/>
      <geom name="backup1_0" type="box" pos="0.03125 0 -0.245" euler="0 0 0" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_1" type="box" pos="0.0307752423 0.00542650555 -0.245" euler="0 0 0.174532925" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_2" type="box" pos="0.0293653944 0.0106881295 -0.245" euler="0 0 0.34906585" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_3" type="box" pos="0.0270632939 0.015625 -0.245" euler="0 0 0.523598776" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_4" type="box" pos="0.0239388888 0.0200871128 -0.245" euler="0 0 0.698131701" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_5" type="box" pos="0.0200871128 0.0239388888 -0.245" euler="0 0 0.872664626" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_6" type="box" pos="0.015625 0.0270632939 -0.245" euler="0 0 1.04719755" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_7" type="box" pos="0.0106881295 0.0293653944 -0.245" euler="0 0 1.22173048" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_8" type="box" pos="0.00542650555 0.0307752423 -0.245" euler="0 0 1.3962634" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_9" type="box" pos="1.91351062e-18 0.03125 -0.245" euler="0 0 1.57079633" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_10" type="box" pos="-0.00542650555 0.0307752423 -0.245" euler="0 0 1.74532925" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_11" type="box" pos="-0.0106881295 0.0293653944 -0.245" euler="0 0 1.91986218" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_12" type="box" pos="-0.015625 0.0270632939 -0.245" euler="0 0 2.0943951" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_13" type="box" pos="-0.0200871128 0.0239388888 -0.245" euler="0 0 2.26892803" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_14" type="box" pos="-0.0239388888 0.0200871128 -0.245" euler="0 0 2.44346095" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_15" type="box" pos="-0.0270632939 0.015625 -0.245" euler="0 0 2.61799388" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_16" type="box" pos="-0.0293653944 0.0106881295 -0.245" euler="0 0 2.7925268" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_17" type="box" pos="-0.0307752423 0.00542650555 -0.245" euler="0 0 2.96705973" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_18" type="box" pos="-0.03125 3.82702125e-18 -0.245" euler="0 0 3.14159265" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_19" type="box" pos="-0.0307752423 -0.00542650555 -0.245" euler="0 0 3.31612558" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_20" type="box" pos="-0.0293653944 -0.0106881295 -0.245" euler="0 0 3.4906585" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_21" type="box" pos="-0.0270632939 -0.015625 -0.245" euler="0 0 3.66519143" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_22" type="box" pos="-0.0239388888 -0.0200871128 -0.245" euler="0 0 3.83972435" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_23" type="box" pos="-0.0200871128 -0.0239388888 -0.245" euler="0 0 4.01425728" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_24" type="box" pos="-0.015625 -0.0270632939 -0.245" euler="0 0 4.1887902" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_25" type="box" pos="-0.0106881295 -0.0293653944 -0.245" euler="0 0 4.36332313" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_26" type="box" pos="-0.00542650555 -0.0307752423 -0.245" euler="0 0 4.53785606" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_27" type="box" pos="-5.74053187e-18 -0.03125 -0.245" euler="0 0 4.71238898" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_28" type="box" pos="0.00542650555 -0.0307752423 -0.245" euler="0 0 4.88692191" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_29" type="box" pos="0.0106881295 -0.0293653944 -0.245" euler="0 0 5.06145483" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_30" type="box" pos="0.015625 -0.0270632939 -0.245" euler="0 0 5.23598776" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_31" type="box" pos="0.0200871128 -0.0239388888 -0.245" euler="0 0 5.41052068" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_32" type="box" pos="0.0239388888 -0.0200871128 -0.245" euler="0 0 5.58505361" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_33" type="box" pos="0.0270632939 -0.015625 -0.245" euler="0 0 5.75958653" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_34" type="box" pos="0.0293653944 -0.0106881295 -0.245" euler="0 0 5.93411946" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup1_35" type="box" pos="0.0307752423 -0.00542650555 -0.245" euler="0 0 6.10865238" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_0" type="box" pos="0.03125 0 0.245" euler="0 0 0" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_1" type="box" pos="0.0307752423 0.00542650555 0.245" euler="0 0 0.174532925" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_2" type="box" pos="0.0293653944 0.0106881295 0.245" euler="0 0 0.34906585" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_3" type="box" pos="0.0270632939 0.015625 0.245" euler="0 0 0.523598776" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_4" type="box" pos="0.0239388888 0.0200871128 0.245" euler="0 0 0.698131701" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_5" type="box" pos="0.0200871128 0.0239388888 0.245" euler="0 0 0.872664626" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_6" type="box" pos="0.015625 0.0270632939 0.245" euler="0 0 1.04719755" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_7" type="box" pos="0.0106881295 0.0293653944 0.245" euler="0 0 1.22173048" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_8" type="box" pos="0.00542650555 0.0307752423 0.245" euler="0 0 1.3962634" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_9" type="box" pos="1.91351062e-18 0.03125 0.245" euler="0 0 1.57079633" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_10" type="box" pos="-0.00542650555 0.0307752423 0.245" euler="0 0 1.74532925" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_11" type="box" pos="-0.0106881295 0.0293653944 0.245" euler="0 0 1.91986218" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_12" type="box" pos="-0.015625 0.0270632939 0.245" euler="0 0 2.0943951" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_13" type="box" pos="-0.0200871128 0.0239388888 0.245" euler="0 0 2.26892803" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_14" type="box" pos="-0.0239388888 0.0200871128 0.245" euler="0 0 2.44346095" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_15" type="box" pos="-0.0270632939 0.015625 0.245" euler="0 0 2.61799388" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_16" type="box" pos="-0.0293653944 0.0106881295 0.245" euler="0 0 2.7925268" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_17" type="box" pos="-0.0307752423 0.00542650555 0.245" euler="0 0 2.96705973" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_18" type="box" pos="-0.03125 3.82702125e-18 0.245" euler="0 0 3.14159265" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_19" type="box" pos="-0.0307752423 -0.00542650555 0.245" euler="0 0 3.31612558" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_20" type="box" pos="-0.0293653944 -0.0106881295 0.245" euler="0 0 3.4906585" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_21" type="box" pos="-0.0270632939 -0.015625 0.245" euler="0 0 3.66519143" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_22" type="box" pos="-0.0239388888 -0.0200871128 0.245" euler="0 0 3.83972435" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_23" type="box" pos="-0.0200871128 -0.0239388888 0.245" euler="0 0 4.01425728" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_24" type="box" pos="-0.015625 -0.0270632939 0.245" euler="0 0 4.1887902" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_25" type="box" pos="-0.0106881295 -0.0293653944 0.245" euler="0 0 4.36332313" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_26" type="box" pos="-0.00542650555 -0.0307752423 0.245" euler="0 0 4.53785606" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_27" type="box" pos="-5.74053187e-18 -0.03125 0.245" euler="0 0 4.71238898" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_28" type="box" pos="0.00542650555 -0.0307752423 0.245" euler="0 0 4.88692191" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_29" type="box" pos="0.0106881295 -0.0293653944 0.245" euler="0 0 5.06145483" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_30" type="box" pos="0.015625 -0.0270632939 0.245" euler="0 0 5.23598776" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_31" type="box" pos="0.0200871128 -0.0239388888 0.245" euler="0 0 5.41052068" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_32" type="box" pos="0.0239388888 -0.0200871128 0.245" euler="0 0 5.58505361" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_33" type="box" pos="0.0270632939 -0.015625 0.245" euler="0 0 5.75958653" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_34" type="box" pos="0.0293653944 -0.0106881295 0.245" euler="0 0 5.93411946" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
      <geom name="backup2_35" type="box" pos="0.0307752423 -0.00542650555 0.245" euler="0 0 6.10865238" size="0.001 0.00277885868 0.005" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="0.0005 1" rgba="0.8 0.5 0.2 1" group="3"/>
    </body>
    <body name="rotor">
      <freejoint name="rotor"/>
      <inertial pos="0 0 0" mass="6.13" diaginertia="0.182 0.182 0.00277"/>
      <geom name="shaft" type="cylinder" size="0.03 0.2975"/>
      <geom name="motor_rotor" type="cylinder" pos="0 0 0.06" size="0.02475 0.02" rgba="0.7 0.4 0.2 1"/>
      <geom name="journal1" type="sphere" pos="0 0 -0.245" size="0.03" contype="1" conaffinity="0" friction="0.1 0.005 0.0001" solref="0.0005 1" group="3"/>
      <geom name="journal2" type="sphere" pos="0 0 0.245" size="0.03" contype="1" conaffinity="0" friction="0.1 0.005 0.0001" solref="0.0005 1" group="3"/>
      <site name="bearing1" pos="0 0 -0.245" size="0.004"/>
      <site name="bearing2" pos="0 0 0.245" size="0.004"/>
      <site name="sensor1" pos="0 0 -0.275" size="0.004"/>
      <site name="sensor2" pos="0 0 0.275" size="0.004"/>
      <site name="motor" pos="0 0 0.06" size="0.004"/>
      <site name="unbalance1" pos="0 0 -0.275" size="0.004"/>
      <site name="unbalance2" pos="0 0 0.275" size="0.004"/>
      <site name="keyphasor" pos="0.03 0 -0.275" size="0.004"/>
    </body>
  </worldbody>
  <actuator>
    <general name="state_amb.int_x1" joint="rotor"/>
    <general name="state_amb.filt_x1" joint="rotor"/>
    <general name="state_amb.int_y1" joint="rotor"/>
    <general name="state_amb.filt_y1" joint="rotor"/>
    <general name="state_amb.int_x2" joint="rotor"/>
    <general name="state_amb.filt_x2" joint="rotor"/>
    <general name="state_amb.int_y2" joint="rotor"/>
    <general name="state_amb.filt_y2" joint="rotor"/>
    <general name="state_amb.int_z" joint="rotor"/>
    <general name="state_amb.filt_z" joint="rotor"/>
    <general name="state_rotor.angle" joint="rotor"/>
  </actuator>
</mujoco>

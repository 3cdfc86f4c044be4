<?xml version="1.0" encoding="UTF-8"?>
<!-- 30 cars on the plaza from t = 0; from t = 20 s one more arrives every 5 s (36 in all),
     stays 60 s after its spawn (the flow's bridge.stay param) and leaves. Sorted by depart. -->
<routes>
    <route id="depot" edges="depot"/>
    <vehicle id="0" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="1" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="2" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="3" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="4" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="5" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="6" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="7" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="8" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="9" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="10" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="11" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="12" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="13" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="14" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="15" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="16" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="17" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="18" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="19" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="20" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="21" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="22" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="23" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="24" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="25" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="26" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="27" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="28" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="29" type="plaza_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <flow id="visitor" type="plaza_car" route="depot" begin="20" end="200" period="5"
          departSpeed="0" departPos="free">
        <param key="bridge.stay" value="60"/>
    </flow>
</routes>
